/**
 * @file fc_cal.c
 * @brief Checks and array forms of the calibration's application.
 */
#include "fieldcal/fc_cal.h"

/* x − x is 0 for a finite x and NaN for NaN and ±inf (IEEE arithmetic: not folded without
 * -ffast-math, which this library is not built with). */
static int Finite(const float x)
{
    return x - x == 0.0f;
}

fc_status fc_cal_check(const fc_triad_cal_f32 *const cal)
{
    int i, j;
    if (cal == NULL) {
        return FC_ERR_NULL;
    }
    if (cal->version != FC_CAL_VERSION) {
        return FC_ERR_VERSION;
    }
    for (i = 0; i < 3; i++) {
        if (!Finite(cal->b[i])) {
            return FC_ERR_NONFINITE;
        }
        for (j = 0; j < 3; j++) {
            if (!Finite(cal->m[i][j])) {
                return FC_ERR_NONFINITE;
            }
        }
    }
    return FC_OK;
}

fc_status fc_apply_array_f32(const fc_triad_cal_f32 *const cal, const float *raw,
                             float *out, size_t n)
{
    const float *end;
    const fc_status status = fc_cal_check(cal);
    float m00, m01, m02, m10, m11, m12, m20, m21, m22, b0, b1, b2;
    if (status != FC_OK) {
        return status;
    }
    if ((raw == NULL || out == NULL) && n > 0) {
        return FC_ERR_NULL;
    }
    /* fc_apply_f32's arithmetic, in the same order, written out with M and b in locals: out
     * cannot alias them, so they stay in registers (12 of the M4F's 32), and -Os does not
     * call fc_apply_f32 once per sample (44 instructions a sample on the M4F, 28 so). */
    m00 = cal->m[0][0], m01 = cal->m[0][1], m02 = cal->m[0][2];
    m10 = cal->m[1][0], m11 = cal->m[1][1], m12 = cal->m[1][2];
    m20 = cal->m[2][0], m21 = cal->m[2][1], m22 = cal->m[2][2];
    b0 = cal->b[0], b1 = cal->b[1], b2 = cal->b[2];
    end = raw + 3 * n;
    for (; raw != end; raw += 3, out += 3) {
        const float d0 = raw[0] - b0, d1 = raw[1] - b1, d2 = raw[2] - b2;
        const float o0 = m00 * d0 + m01 * d1 + m02 * d2;
        /* A NaN or inf in raw − b reaches every component (0 · inf is NaN), so the first one
         * tells: o0 − o0 is 0 for a finite o0 and NaN otherwise, so one self-comparison (no
         * zero to compare with) a sample, after the arithmetic. */
        const float z = o0 - o0;
        out[0] = o0;
        out[1] = m10 * d0 + m11 * d1 + m12 * d2;
        out[2] = m20 * d0 + m21 * d1 + m22 * d2;
        if (z != z) {
            return FC_ERR_NONFINITE;
        }
    }
    return FC_OK;
}

fc_status fc_apply_array_i16(const fc_triad_cal_f32 *const cal, const int16_t *const raw,
                             float *const out, size_t n)
{
    size_t i;
    fc_triad_cal_f32 c;
    const fc_status status = fc_cal_check(cal);
    if (status != FC_OK) {
        return status;
    }
    if ((raw == NULL || out == NULL) && n > 0) {
        return FC_ERR_NULL;
    }
    c = *cal; /* as in fc_apply_array_f32 */
    for (i = 0; i < n; i++) {
        const float r[3] = {(float)raw[3 * i], (float)raw[3 * i + 1], (float)raw[3 * i + 2]};
        fc_apply_f32(&c, r, out + 3 * i);
    }
    return FC_OK;
}

const char *fc_status_name(const fc_status status)
{
    switch (status) {
    case FC_OK: return "ok";
    case FC_ERR_NULL: return "null pointer";
    case FC_ERR_VERSION: return "calibration struct of another version";
    case FC_ERR_NONFINITE: return "NaN or inf in the input";
    case FC_ERR_SETTINGS: return "settings out of range";
    case FC_ERR_TOO_FEW_POSES: return "too few poses";
    case FC_ERR_DEGENERATE: return "the poses lie on a plane or a line";
    case FC_ERR_NOT_ELLIPSOID: return "the fitted quadric is not an ellipsoid";
    case FC_ERR_SINGULAR: return "the poses cannot determine the model";
    case FC_ERR_FULL: return "the pose store is full";
    case FC_ERR_NOT_CONVERGED: return "the refinement did not converge";
    }
    return "unknown status";
}
