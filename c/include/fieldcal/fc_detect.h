/**
 * @file fc_detect.h
 * @brief Streaming static-pose detector with a gyro gate, and the per-pose accumulator, in
 * constant memory (the still-window test of src/fieldcal/static.py, sample by sample).
 *
 * Samples are reduced to blocks of window_s / blocks_per_window seconds (count, mean and
 * scatter per axis, gyro mean). Each block is still when the accel variance trace over the
 * window of blocks centred on it is under ratio × reference and the gyro rate across the
 * window's gravity direction (still level removed) is under the gate. A run of still blocks,
 * trimmed by settle_s at both ends and at least min_pose_s long, is a pose; a run that follows
 * the previous pose within three windows in the same orientation (means within 5 standard
 * errors) continues it.
 *
 * Every pose's var is its batch variance, as Python weighs it (fc_poses.h): the batch means
 * are kept for every batch size up to FC_BATCHES blocks while the pose is built.
 *
 * A hold noisier than the still noise (hand-held) is a pose too, weighted by its own noise
 * (static._noisier_holds and _steady_noisier_holds): a run of windows under 16 × the
 * threshold with the gyro quiet, trimmed, at least min_pose_s long, less than half covered by
 * ordinary poses, whose variance trace is above the threshold and which is steady. Steady is
 * Python's: its batch means scatter no more than the χ² ratio quantile allows, and no
 * window-long segment's variance trace lies outside the χ² ratio quantiles against the pooled
 * one (Bonferroni over the segments; Python takes count // window equal parts, which needs the
 * length in advance). Such a
 * pose replaces the ordinary poses found inside it, so `poses.count` can go down when it ends.
 */
#ifndef FC_DETECT_H
#define FC_DETECT_H

#include <stdint.h>

#include "fc_config.h"
#include "fc_poses.h"
#include "fc_status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Detector settings; durations in seconds. Public. */
typedef struct {
    double rate_hz;           /* sample rate, Hz (double: block counts round it as static.py does) */
    float window_s;           /* motion-statistic window (1 s) */
    float settle_s;           /* trimmed from both ends of every still run (0.25 s) */
    float min_pose_s;         /* shortest pose kept, after trimming (1 s) */
    uint32_t blocks_per_window; /* detector resolution within a window (10) */
    /* Still when the window variance trace < ratio × reference. 0: the χ² ratio quantile of
     * the window's samples at false alarm 1e-5 (Wilson–Hilferty, as stats.chi2_ratio_quantile). */
    float threshold_ratio;
    /* Still-window variance trace, raw units². 0: learned, starting from the first full
     * window (hold the device still at the start) and tracking the median of the still
     * windows. */
    float noise_reference;
    float noise_floor;        /* smallest reference, raw units² (quantisation: 3 · LSB² / 4) */
    float gyro_rad_s_per_unit; /* rad/s per raw gyro unit; 0: no gyro gate */
    float gyro_gate_rad_s;    /* largest rate across gravity in a still window (0.5 °/s) */
} fc_detect_cfg;

/** The defaults of static.DetectorSettings, at 100 Hz, gate off. */
extern const fc_detect_cfg fc_detect_default_cfg;

/** One block's statistics (private). Its sample count is not kept: every block has `length`
 * samples but the last one fc_detect_finish completes (fc_detector.tail_n). */
typedef struct {
    /* time of its first and last sample, s: float, as the poses report them */
    float t_first, t_last;
    float mean[3];          /* accel mean minus the stream's reference sample, raw units */
    float m2[3];            /* Σ (x − mean)², raw units² */
    float gyro[3];          /* gyro mean, raw units */
} fc_block;

/** The batch means of a pose being built, for every batch size of 1 .. FC_BATCHES blocks
 * (private): Python takes count // 20 blocks a batch (static.pose_from_blocks), and count is
 * known only when the pose ends. One running sum of n·(block mean − shift) and, per size, its
 * value at the last batch boundary: a batch's sum is the difference. Float: the shift (the
 * first block's mean) leaves only the noise. */
typedef struct {
    float shift[3];
    float sum[3];                   /* Σ n·(mean − shift) over the blocks so far */
    uint32_t n, blocks;
    float at[FC_BATCHES][3];        /* sum at the last boundary of batches of j + 1 blocks */
    uint32_t n_at[FC_BATCHES];      /* n there */
    float s2[FC_BATCHES][3];        /* Σ (batch sum)² / batch n over the complete batches */
} fc_batches;

/** Detector state. All members are private. */
typedef struct {
    /* the settings used after fc_detect_init (fc_detect_cfg), and the counts from them */
    float noise_floor, gyro_scale, gyro_gate;
    int track;              /* the reference follows the still windows (noise_reference 0) */
    uint32_t length, half, settle, min_samples, full_samples;
    float ratio;
    double reference;       /* current still-window variance trace, raw units² */
    int learned;            /* reference set (given, or from the first full window) */
    double ref[3];          /* first accel sample: every sum is about it (offset-binary counts) */
    int started;
    /* block being filled: sums about ref, double */
    double bs[3], bss[3], bg[3], bt0, bt1;
    uint32_t bn;
    fc_block ring[FC_DETECT_RING];
    uint32_t blocks;        /* blocks completed */
    uint32_t slot;          /* ring slot of the next block */
    /* the sample count of block `tail` (the one fc_detect_finish completes, if short) */
    uint32_t tail, tail_n;
    /* the window's sums over blocks [win_lo, win_hi) (about ref, double), summed afresh when
     * win_lo reaches win_fresh */
    uint32_t win_lo, win_hi, win_fresh;
    double wn, ws[3], wss[3], wg[3];
    uint32_t decided;       /* blocks judged */
    double gyro_level[3];
    uint32_t gyro_level_n;  /* windows in the gyro's still level */
    /* current run of still blocks and the pose it builds (sums about ref, double) */
    int in_run;
    uint32_t run_first;
    double ps[3], pss[3];
    float pt0, pt1;
    uint32_t pn;
    fc_batches run_batches;
    uint32_t last_pose_end; /* block after the last pose's run, for the same-orientation rule */
#if FC_WITH_NOISY_HOLDS
    /* current run of near-still windows, a candidate noisier hold (sums about ref, double) */
    int in_near;
    uint32_t near_first, near_count, covered, nn;
    double ns[3], nss[3];
    float nt0, nt1;
    /* its window-long segments: the one filling (g) and the last complete one (h), held back
     * so that a short remainder joins it */
    double gs[3], gss[3], hs[3], hss[3];
    uint32_t gn, gblocks, hn;
    /* the committed segments: count, Σ dof·trace, Σ dof, extreme traces */
    uint32_t segments;
    double seg_dof_trace, seg_dof, seg_min, seg_max;
    fc_batches near_batches;
#endif
    int have_last;
    uint32_t rejected_full; /* poses dropped because the store was full */
} fc_detector;

/**
 * @brief Set up a detector.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_SETTINGS (rate or durations not positive, or a window
 * plus settling longer than FC_DETECT_RING blocks).
 */
fc_status fc_detect_init(fc_detector *d, const fc_detect_cfg *cfg);

/**
 * @brief Feed one sample.
 * @param t_s Sample time, s (monotonic).
 * @param accel Accel, raw units, sensor frame.
 * @param gyro Gyro, raw units, or NULL (no gate for this sample).
 * @param poses Poses found so far; a pose is appended when its still run ends, and a noisier
 * hold, when it ends, replaces the ordinary poses found inside it (count can go down).
 * @return FC_OK; FC_ERR_NULL; FC_ERR_NONFINITE (the sample is skipped, the state unchanged);
 * FC_ERR_FULL (a pose was found but poses holds FC_MAX_POSES already: it is dropped).
 */
fc_status fc_detect_update(fc_detector *d, double t_s, const float accel[3],
                           const float gyro[3], fc_poses *poses);

/**
 * @brief End of the stream: judge the last blocks and close the last run. A new stream starts
 * with fc_detect_init().
 * @return as fc_detect_update().
 */
fc_status fc_detect_finish(fc_detector *d, fc_poses *poses);

/** @brief The still-window reference in use, raw units² (0 before the first full window). */
float fc_detect_reference(const fc_detector *d);

#ifdef __cplusplus
}
#endif

#endif /* FC_DETECT_H */
