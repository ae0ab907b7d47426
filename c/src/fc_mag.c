/**
 * @file fc_mag.c
 * @brief Magnetometer closed form (see fc_mag.h).
 */
#include <math.h>
#include <string.h>

#include "fieldcal/fc_mag.h"
#include "fc_linalg.h"

fc_status fc_mag_fit(const fc_moments *const moments, const float field,
                     fc_triad_cal_f32 *const cal)
{
    fc_quadric q;
    fc_ellipsoid e;
    double a[9], values[3], vectors[9];
    fc_status status;
    int i, j, k;
    if (moments == NULL || cal == NULL) {
        return FC_ERR_NULL;
    }
    if (!(field > 0.0f && field < 1e30f)) {
        return FC_ERR_SETTINGS;
    }
    status = fc_ellipsoid_solve(moments, &q);
    if (status == FC_OK) {
        status = fc_ellipsoid_of(&q, &e);
    }
    if (status != FC_OK) {
        return status;
    }
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            a[i * 3 + j] = 0.5 * (e.shape[i][j] + e.shape[j][i]);
        }
    }
    fc_la_eigh(a, values, vectors, 3);
    if (!(values[0] > 0.0)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    for (i = 0; i < 3; i++) {
        if (!(fabs(e.centre[i]) < 3e38)) {
            return FC_ERR_NOT_ELLIPSOID;
        }
        for (j = 0; j < 3; j++) {
            double s = 0.0;
            for (k = 0; k < 3; k++) {
                s += vectors[i * 3 + k] * sqrt(values[k]) * vectors[j * 3 + k];
            }
            a[i * 3 + j] = field * s;
            if (!(fabs(a[i * 3 + j]) < 3e38)) { /* no float holds it */
                return FC_ERR_NOT_ELLIPSOID;
            }
        }
    }
    cal->version = FC_CAL_VERSION;
    for (i = 0; i < 3; i++) {
        cal->b[i] = (float)e.centre[i];
        for (j = 0; j < 3; j++) {
            cal->m[i][j] = (float)a[i * 3 + j];
        }
    }
    return FC_OK;
}
