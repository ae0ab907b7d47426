/**
 * @file fc_config.h
 * @brief Build-time sizes: every buffer of the library is fixed by these (no heap). Override
 * with -D at build time.
 */
#ifndef FC_CONFIG_H
#define FC_CONFIG_H

/** Poses the accumulator keeps (each 36 bytes). */
#ifndef FC_MAX_POSES
#define FC_MAX_POSES 32
#endif

/** Blocks of the detector's ring: a centred window (2·half + 1) plus the settling trim. */
#ifndef FC_DETECT_RING
#define FC_DETECT_RING 20
#endif

#endif /* FC_CONFIG_H */
