/**
 * @file fc_poses.h
 * @brief The static poses the detector finds and the fits read (caller-owned, fixed size).
 */
#ifndef FC_POSES_H
#define FC_POSES_H

#include <stdint.h>

#include "fc_config.h"

#ifdef __cplusplus
extern "C" {
#endif

/** One static pose: the mean and per-sample scatter of the accel over its samples (40 bytes). */
typedef struct {
    float mean[3];   /* accel mean, raw units, sensor frame */
    /* per-axis per-sample variance implied by the scatter of its ≈ 20 batch means (Python's
     * batch_variance: it sees coloured noise), raw units²; the sample variance when the pose
     * has fewer than 3 batches */
    float var[3];
    float t_start_s; /* first sample used, seconds (sample index / rate without time) */
    float t_end_s;   /* last sample used, seconds */
    uint32_t n;      /* samples averaged */
    /* 1: a hold noisier than the still noise but steady (static's own_noise): the fit weights
     * it by its own variance and leaves it out of the pooled noise. */
    uint16_t own_noise;
    uint16_t dof;    /* degrees of freedom of var: batches − 1, or n − 1 (at most 65535) */
} fc_pose_f32;

/** Up to FC_MAX_POSES poses in the order found. All members public. */
typedef struct {
    uint32_t count;
    fc_pose_f32 pose[FC_MAX_POSES];
} fc_poses;

#ifdef __cplusplus
}
#endif

#endif /* FC_POSES_H */
