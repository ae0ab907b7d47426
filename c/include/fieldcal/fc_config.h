/**
 * @file fc_config.h
 * @brief Build-time sizes and features: every buffer of the library is fixed by these (no
 * heap). Override with -D at build time (CMake: -DFC_WITH_...=OFF sets the features).
 */
#ifndef FC_CONFIG_H
#define FC_CONFIG_H

/** Poses the accumulator keeps (each 40 bytes). */
#ifndef FC_MAX_POSES
#define FC_MAX_POSES 32
#endif

/** Blocks of the detector's ring (44 bytes each): at least the centred window (2·half + 1,
 * 11 at the default 10 blocks per window) and half + settle + 1 (settle_s up to half a window
 * at the defaults). */
#ifndef FC_DETECT_RING
#define FC_DETECT_RING 11
#endif

/** 1: the detector also keeps holds noisier than the still noise (hand-held) as poses of
 * their own noise, as Python does. 0 leaves that code and its state out (a noisier hold is
 * then no pose; its still stretches, if any, are). */
#ifndef FC_WITH_NOISY_HOLDS
#define FC_WITH_NOISY_HOLDS 1
#endif

/** Batch sizes, in blocks, whose batch means a pose keeps while it is built, so that its
 * noise can be Python's batch variance (count // 20 blocks a batch, known when the pose
 * ends): exact for poses shorter than 20 · (FC_BATCHES + 1) blocks (14 s at the default 10
 * blocks a second); a longer pose uses batches of FC_BATCHES blocks. At least 1; 28 bytes
 * each, twice with noisier holds. */
#ifndef FC_BATCHES
#define FC_BATCHES 6
#endif

/** 1: the library has fc_coverage_assess (fc_coverage.c), fc_accel_refine (fc_refine.c),
 * fc_mag_fit (fc_mag.c). A firmware that does not call one links without it anyway
 * (-ffunction-sections, --gc-sections); these leave the source out of the build and its
 * declarations out of fieldcal.h. */
#ifndef FC_WITH_COVERAGE
#define FC_WITH_COVERAGE 1
#endif
#ifndef FC_WITH_REFINE
#define FC_WITH_REFINE 1
#endif
#ifndef FC_WITH_MAG
#define FC_WITH_MAG 1
#endif

#endif /* FC_CONFIG_H */
