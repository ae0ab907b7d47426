/**
 * @file fc_config.h
 * @brief Build-time sizes: every buffer of the library is fixed by these (no heap). Override
 * with -D at build time.
 */
#ifndef FC_CONFIG_H
#define FC_CONFIG_H

/** Poses the accumulator keeps (each 40 bytes). */
#ifndef FC_MAX_POSES
#define FC_MAX_POSES 32
#endif

/** Blocks of the detector's ring (48 bytes each): at least the centred window (2·half + 1,
 * 11 at the default 10 blocks per window) and half + settle + 1. */
#ifndef FC_DETECT_RING
#define FC_DETECT_RING 12
#endif

#endif /* FC_CONFIG_H */
