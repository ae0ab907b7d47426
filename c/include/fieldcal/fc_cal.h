/**
 * @file fc_cal.h
 * @brief The calibration of one triad, as `fieldcal export --format c-header` writes it, and
 * its application: calibrated = M · (raw − b) (SPEC's calibration file, correction).
 *
 * The block between the two "fieldcal:fc_triad_cal_f32" markers is the one definition of the
 * struct: the exporter writes the same text under the same guard, so a unit that includes both
 * this header and an exported one sees one type (tests/test_clib.py checks the text is equal).
 */
#ifndef FC_CAL_H
#define FC_CAL_H

#include <stddef.h>
#include <stdint.h>

#include "fc_status.h"

#ifdef __cplusplus
extern "C" {
#endif

/* fieldcal:fc_triad_cal_f32 begin */
#ifndef FC_TRIAD_CAL_F32_DEFINED
#define FC_TRIAD_CAL_F32_DEFINED
/** Layout version of fc_triad_cal_f32; a struct holding another is refused. */
#define FC_CAL_VERSION 1u
/** One triad's calibration: calibrated = m (raw - b). Row-major m. */
typedef struct {
    uint32_t version; /* FC_CAL_VERSION of the layout that wrote it */
    float m[3][3];    /* M, calibrated units per raw unit (m/s^2, rad/s, field units) */
    float b[3];       /* b, raw units (counts, g, deg/s, ...) */
} fc_triad_cal_f32;
#endif
/* fieldcal:fc_triad_cal_f32 end */

/**
 * @brief calibrated = M (raw − b), float32 throughout (the exported header's fieldcal_apply).
 * No checks: for a struct already accepted by fc_cal_check().
 * @param cal Calibration.
 * @param raw Raw sample, raw units, sensor frame.
 * @param out Calibrated sample, calibrated units, platform frame; may not alias raw.
 */
static inline void fc_apply_f32(const fc_triad_cal_f32 *const cal, const float raw[3],
                                float out[3])
{
    /* All three before any store: a store to out may alias cal, and would make the compiler
     * load M again for each component. */
    const float d0 = raw[0] - cal->b[0], d1 = raw[1] - cal->b[1], d2 = raw[2] - cal->b[2];
    const float o0 = cal->m[0][0] * d0 + cal->m[0][1] * d1 + cal->m[0][2] * d2;
    const float o1 = cal->m[1][0] * d0 + cal->m[1][1] * d1 + cal->m[1][2] * d2;
    const float o2 = cal->m[2][0] * d0 + cal->m[2][1] * d1 + cal->m[2][2] * d2;
    out[0] = o0;
    out[1] = o1;
    out[2] = o2;
}

/**
 * @brief Whether a calibration struct can be applied.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_VERSION (another layout version); FC_ERR_NONFINITE
 * (a NaN or inf in m or b).
 */
fc_status fc_cal_check(const fc_triad_cal_f32 *const cal);

/**
 * @brief Apply to n float samples (raw[i*3 + k]); checks the struct first and every result.
 * @param raw n × 3 raw samples, raw units.
 * @param out n × 3 calibrated samples; may not alias raw.
 * @return fc_cal_check()'s status, or FC_ERR_NONFINITE at the first sample that is NaN or inf
 * (out then holds the samples before it and its non-finite result, and is left unwritten
 * after it).
 */
fc_status fc_apply_array_f32(const fc_triad_cal_f32 *const cal, const float *const raw,
                             float *const out, size_t n);

/**
 * @brief Apply to n int16 samples (counts), converted to float exactly.
 * @return fc_cal_check()'s status.
 */
fc_status fc_apply_array_i16(const fc_triad_cal_f32 *const cal, const int16_t *const raw,
                             float *const out, size_t n);

/**
 * @brief Gyro with g-sensitivity: ω = M (raw − b) − G f (SPEC, gyro), f the calibrated accel
 * at the same instant.
 * @param gyro The gyro's calibration (rad/s per raw unit).
 * @param g_sens G, row-major, rad/s per m/s^2 (sensors.gyro.g_sensitivity.matrix).
 * @param raw Raw gyro sample, raw units.
 * @param accel_m_s2 Calibrated accel, m/s^2, platform frame.
 * @param out_rad_s ω, rad/s, platform frame.
 */
static inline void fc_gyro_apply_gsens_f32(const fc_triad_cal_f32 *const gyro,
                                           const float g_sens[3][3], const float raw[3],
                                           const float accel_m_s2[3], float out_rad_s[3])
{
    int i;
    fc_apply_f32(gyro, raw, out_rad_s);
    for (i = 0; i < 3; i++) {
        out_rad_s[i] -= g_sens[i][0] * accel_m_s2[0] + g_sens[i][1] * accel_m_s2[1]
                        + g_sens[i][2] * accel_m_s2[2];
    }
}

#ifdef __cplusplus
}
#endif

#endif /* FC_CAL_H */
