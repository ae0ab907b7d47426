/**
 * @file fc_mag.h
 * @brief Magnetometer hard and soft iron from the ellipsoid moments: the symmetric closed form
 * of src/fieldcal/mag.py (mag._sym_from_quadric after the Li–Griffiths fit), for samples
 * streamed into fc_moments while the device tumbles.
 */
#ifndef FC_MAG_H
#define FC_MAG_H

#include "fc_cal.h"
#include "fc_ellipsoid.h"
#include "fc_status.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief Hard iron b = the ellipsoid's centre and symmetric soft iron M = field · F^½
 * (F the normalised shape), so that |M (raw − b)| = field on the fitted ellipsoid.
 * @param moments The samples (raw units), at least FC_ELLIPSOID_MIN_POINTS.
 * @param field Reference field norm in the calibrated unit (µT), or 1 for a unit-norm field.
 * @param cal Out: M and b.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_SETTINGS (field not positive and finite); the statuses
 * of fc_ellipsoid_solve().
 */
fc_status fc_mag_fit(const fc_moments *moments, float field, fc_triad_cal_f32 *cal);

#ifdef __cplusplus
}
#endif

#endif /* FC_MAG_H */
