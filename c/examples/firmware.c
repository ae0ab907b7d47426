/**
 * @file firmware.c
 * @brief The calibration on the device, as firmware does it: accumulate while the user turns
 * the device, prompt from the coverage, fit (closed form, then refined), store, apply. The
 * board provides the functions declared in firmware.h (examples/firmware_host.c simulates one).
 * Built with FC_WITH_COVERAGE 0 it does not prompt (it fits when the stream ends); with
 * FC_WITH_REFINE 0 it stores the closed form (bench/clib.py measures each configuration).
 */
#include "firmware.h"

/* Every state is the caller's (here static: no heap, no large stack frame). */
static fc_detector detector;
static fc_poses poses;

fc_status firmware_calibrate(const double rate_hz, const float gyro_rad_s_per_unit,
                             fc_triad_cal_f32 *const cal)
{
    fc_detect_cfg cfg = fc_detect_default_cfg;
#if FC_WITH_COVERAGE
    fc_coverage cov;
    uint32_t seen = 0u;
#endif
    fc_accel_fit_f32 fit;
    float accel[3], gyro[3];
    double t_s;
    fc_status status;

    cfg.rate_hz = rate_hz;
    cfg.gyro_rad_s_per_unit = gyro_rad_s_per_unit;
    status = fc_detect_init(&detector, &cfg);
    if (status != FC_OK) {
        return status;
    }
    poses.count = 0u;
    board_prompt("hold the device still", NULL);
    while (board_read_imu(&t_s, accel, gyro)) {
        /* FC_ERR_NONFINITE: a bad sample is skipped; FC_ERR_FULL: enough poses kept. */
        (void)fc_detect_update(&detector, t_s, accel, gyro, &poses);
#if FC_WITH_COVERAGE
        if (poses.count == seen) {
            continue;
        }
        seen = poses.count; /* a new pose: say what to hold next, or that it is enough */
        status = fc_coverage_assess(&poses, &cov);
        if (status != FC_OK) {
            return status;
        }
        if (cov.verdict == FC_VERDICT_GOOD) {
            break;
        }
        board_prompt("next, hold the device with", fc_canonical_names[cov.advice[0]]);
#endif
    }
    (void)fc_detect_finish(&detector, &poses);
#if FC_WITH_COVERAGE
    status = fc_coverage_assess(&poses, &cov);
    if (status == FC_OK && cov.verdict == FC_VERDICT_INSUFFICIENT) {
        status = FC_ERR_TOO_FEW_POSES;
    }
#endif
    if (status == FC_OK) {
        status = fc_accel_closed_form(&poses, 9.80665f, &fit);
    }
#if FC_WITH_REFINE
    if (status == FC_OK) {
        status = fc_accel_refine(&poses, 9.80665f, &fit);
    }
#endif
    if (status != FC_OK) {
        board_prompt("calibration refused:", fc_status_name(status));
        return status;
    }
    *cal = fit.cal;
    board_store(cal);
    return FC_OK;
}

void firmware_apply(const fc_triad_cal_f32 *const cal, const float raw[3], float out_m_s2[3])
{
    fc_apply_f32(cal, raw, out_m_s2);
}
