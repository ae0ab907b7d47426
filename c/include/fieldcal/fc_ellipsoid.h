/**
 * @file fc_ellipsoid.h
 * @brief Li–Griffiths ellipsoid-specific least squares (METHODS §2) and the structured factor
 * (METHODS §1), in fixed work space; the maths of src/fieldcal/ellipsoid.py.
 */
#ifndef FC_ELLIPSOID_H
#define FC_ELLIPSOID_H

#include <stddef.h>
#include <stdint.h>

#include "fc_status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Fewest points of a 10-coefficient quadric with redundancy (ellipsoid.MIN_POINTS). */
#define FC_ELLIPSOID_MIN_POINTS 10u

/** xᵀ A x + 2 pᵀ x + h = 0 in the units of the points; overall scale and sign arbitrary. */
typedef struct {
    double a[3][3];   /* A, symmetric */
    double p[3];      /* p */
    double h;         /* h */
    double k;         /* Li–Griffiths constraint parameter the fit settled on (4 unless elongated) */
} fc_quadric;

/** Centre and normalised shape of an ellipsoid: (x − centre)ᵀ shape (x − centre) = 1. */
typedef struct {
    double centre[3];   /* g₀ = −A⁻¹p, units of the points */
    double shape[3][3]; /* F = A / (pᵀA⁻¹p − h), units⁻² */
} fc_ellipsoid;

/**
 * Streaming design moments of an ellipsoid fit: Σ d dᵀ (packed upper triangle, double) of the
 * points taken about the first one, so that any constant offset (offset-binary counts) costs no
 * precision. Constant memory (456 bytes) for any number of points. All members are private.
 */
typedef struct {
    double ref[3];
    double s[55];
    uint32_t n;
} fc_moments;

/** @brief Empty accumulator. @return FC_OK or FC_ERR_NULL. */
fc_status fc_moments_init(fc_moments *m);

/**
 * @brief Add one point (raw units).
 * @return FC_OK; FC_ERR_NULL; FC_ERR_NONFINITE (the point is not added).
 */
fc_status fc_moments_add(fc_moments *m, const float x[3]);

/**
 * @brief Li–Griffiths fit from accumulated moments (see fc_ellipsoid_fit()).
 * @return as fc_ellipsoid_fit().
 */
fc_status fc_ellipsoid_solve(const fc_moments *m, fc_quadric *out);

/**
 * @brief Fit a quadric by Li–Griffiths (k = 4, raised by bisection when the k = 4 fit has an
 * axis ratio above 1.8, as ellipsoid.fit does).
 *
 * The 10 × 10 design moments are summed in double about the first point
 * (fc_moments) and then taken exactly to the points centred on their mean and scaled by their
 * RMS radius, as ellipsoid.fit normalises them: offset-binary counts (any constant offset)
 * condition the fit like centred data. Work space: about 2.5 KB of stack, no heap.
 * @param points Point i at points[i * stride + 0..2], any unit.
 * @param stride Floats between consecutive points (3 for a packed n × 3 array).
 * @param n Number of points, ≥ FC_ELLIPSOID_MIN_POINTS.
 * @param out The quadric, in the units of the points.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_TOO_FEW_POSES; FC_ERR_NONFINITE; FC_ERR_DEGENERATE
 * (coincident, coplanar or collinear points); FC_ERR_NOT_ELLIPSOID.
 */
fc_status fc_ellipsoid_fit(const float *points, size_t stride, uint32_t n, fc_quadric *out);

/**
 * @brief Centre and normalised shape of a quadric.
 * @return FC_OK, or FC_ERR_NOT_ELLIPSOID when A is not definite or the shape not positive
 * definite (Quadric.is_ellipsoid).
 */
fc_status fc_ellipsoid_of(const fc_quadric *q, fc_ellipsoid *out);

/**
 * @brief E with EᵀE = shape and the zero pattern [[*,0,*],[*,*,*],[0,0,*]], positive diagonal
 * (ellipsoid.structured_factor; METHODS §1).
 * @return FC_OK, or FC_ERR_NOT_ELLIPSOID when shape is not positive definite.
 */
fc_status fc_structured_factor(const double shape[3][3], double e[3][3]);

#ifdef __cplusplus
}
#endif

#endif /* FC_ELLIPSOID_H */
