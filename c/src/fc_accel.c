/**
 * @file fc_accel.c
 * @brief Accelerometer closed form (see fc_accel.h).
 */
#include <math.h>
#include <stddef.h>

#include "fieldcal/fc_accel.h"
#include "fieldcal/fc_ellipsoid.h"
#include "fc_linalg.h"

fc_status fc_accel_model_of(const double m[3][3], const double b[3], fc_accel_fit_f32 *const out)
{
    double d[3][3];
    int i, j;
    if (m == NULL || b == NULL || out == NULL) {
        return FC_ERR_NULL;
    }
    if (!(m[0][0] > 0.0 && m[1][1] > 0.0 && m[2][2] > 0.0) || !fc_la_inverse3(m, d)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    /* Every number must fit a float (a double beyond FLT_MAX has no float to convert to). */
    for (i = 0; i < 3; i++) {
        if (!(fabs(b[i]) < 3e38)) {
            return FC_ERR_NOT_ELLIPSOID;
        }
        for (j = 0; j < 3; j++) {
            if (!(fabs(m[i][j]) < 3e38) || !(fabs(d[i][j]) < 3e38)) {
                return FC_ERR_NOT_ELLIPSOID;
            }
        }
    }
    out->cal.version = FC_CAL_VERSION;
    for (i = 0; i < 3; i++) {
        out->bias[i] = (float)b[i];
        out->cal.b[i] = (float)b[i];
        out->scale[i] = (float)d[i][i];
        for (j = 0; j < 3; j++) {
            out->cal.m[i][j] = (float)m[i][j];
        }
    }
    out->alpha = fc_la_to_float(d[0][2] / d[0][0]);
    out->beta = fc_la_to_float(d[1][0] / d[1][1]);
    out->gamma = fc_la_to_float(d[1][2] / d[1][1]);
    return FC_OK;
}

fc_status fc_accel_from_quadric(const fc_quadric *const q, const float gravity_m_s2,
                                fc_accel_fit_f32 *const out, double m[3][3])
{
    fc_ellipsoid e;
    double factor[3][3];
    int j, k;
    fc_status status;
    if (q == NULL || out == NULL || m == NULL) {
        return FC_ERR_NULL;
    }
    if (!(gravity_m_s2 > 0.0f && gravity_m_s2 < 1e30f)) {
        return FC_ERR_SETTINGS;
    }
    status = fc_ellipsoid_of(q, &e);
    if (status == FC_OK) {
        status = fc_structured_factor((const double(*)[3])e.shape, factor);
    }
    if (status != FC_OK) {
        return status;
    }
    /* F = EᵀE/g², so the structured factor of F is E/g: M = g · factor. */
    for (j = 0; j < 3; j++) {
        for (k = 0; k < 3; k++) {
            m[j][k] = gravity_m_s2 * factor[j][k];
        }
    }
    out->residual_rms = out->residual_max_abs = out->birge_ratio = 0.0f;
    out->poses = 0u;
    for (j = 0; j < 9; j++) {
        out->sigma[j] = 0.0f;
    }
    return fc_accel_model_of((const double(*)[3])m, e.centre, out);
}

fc_status fc_accel_closed_form(const fc_poses *const poses, const float gravity_m_s2,
                               fc_accel_fit_f32 *const out)
{
    fc_quadric q;
    double m[3][3], b[3], sum2 = 0.0, worst = 0.0;
    uint32_t i;
    int j, k;
    fc_status status;
    if (poses == NULL || out == NULL) {
        return FC_ERR_NULL;
    }
    if (poses->count > FC_MAX_POSES) {
        return FC_ERR_SETTINGS;
    }
    if (!(gravity_m_s2 > 0.0f && gravity_m_s2 < 1e30f)) {
        return FC_ERR_SETTINGS;
    }
    status = fc_ellipsoid_fit(poses->pose[0].mean, sizeof(fc_pose_f32) / sizeof(float),
                              poses->count, &q);
    if (status == FC_OK) {
        status = fc_accel_from_quadric(&q, gravity_m_s2, out, m);
    }
    if (status != FC_OK) {
        return status;
    }
    {
        fc_ellipsoid e;
        fc_ellipsoid_of(&q, &e);
        for (j = 0; j < 3; j++) {
            b[j] = e.centre[j];
        }
    }
    for (i = 0; i < poses->count; i++) {
        double z2 = 0.0, r;
        for (j = 0; j < 3; j++) {
            double z = 0.0;
            for (k = 0; k < 3; k++) {
                z += m[j][k] * ((double)poses->pose[i].mean[k] - b[k]);
            }
            z2 += z * z;
        }
        r = sqrt(z2) - gravity_m_s2;
        sum2 += r * r;
        if (fabs(r) > worst) {
            worst = fabs(r);
        }
    }
    out->residual_rms = fc_la_to_float(sqrt(sum2 / poses->count));
    out->residual_max_abs = fc_la_to_float(worst);
    out->poses = poses->count;
    return FC_OK;
}
