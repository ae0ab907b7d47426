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

fc_status fc_apply_array_f32(const fc_triad_cal_f32 *const cal, const float *const raw,
                             float *const out, size_t n)
{
    size_t i;
    const fc_status status = fc_cal_check(cal);
    if (status != FC_OK) {
        return status;
    }
    if ((raw == NULL || out == NULL) && n > 0) {
        return FC_ERR_NULL;
    }
    for (i = 0; i < n; i++) {
        const float *const r = raw + 3 * i;
        if (!Finite(r[0]) || !Finite(r[1]) || !Finite(r[2])) {
            return FC_ERR_NONFINITE;
        }
        fc_apply_f32(cal, r, out + 3 * i);
    }
    return FC_OK;
}

fc_status fc_apply_array_i16(const fc_triad_cal_f32 *const cal, const int16_t *const raw,
                             float *const out, size_t n)
{
    size_t i;
    const fc_status status = fc_cal_check(cal);
    if (status != FC_OK) {
        return status;
    }
    if ((raw == NULL || out == NULL) && n > 0) {
        return FC_ERR_NULL;
    }
    for (i = 0; i < n; i++) {
        const float r[3] = {(float)raw[3 * i], (float)raw[3 * i + 1], (float)raw[3 * i + 2]};
        fc_apply_f32(cal, r, out + 3 * i);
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
