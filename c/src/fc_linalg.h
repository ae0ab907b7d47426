/**
 * @file fc_linalg.h
 * @brief Small dense linear algebra in double on caller-owned row-major arrays (internal).
 *
 * Sizes are at most 10: the ellipsoid's design moments. Only sqrt and fabs from libm.
 */
#ifndef FC_LINALG_H
#define FC_LINALG_H

#include <math.h>

/**
 * @brief x as a float, ±inf beyond the float range: C99 leaves the conversion of a double
 * outside it undefined (IEC 60559 targets give inf; this makes every target do so).
 */
static inline float fc_la_to_float(const double x)
{
    if (x > 3.4028234663852886e38) {
        return (float)HUGE_VAL;
    }
    if (x < -3.4028234663852886e38) {
        return (float)-HUGE_VAL;
    }
    return (float)x;
}

/** Unit roundoff of double. */
#define FC_EPS 2.220446049250313e-16

/**
 * @brief In-place lower Cholesky factor L (a = L Lᵀ) of the n × n symmetric a; the upper
 * triangle is zeroed.
 * @return 1, or 0 when a pivot is not above n·eps times the largest diagonal entry (a is not
 * positive definite by the rank test).
 */
int fc_la_cholesky(double *a, int n);

/** @brief Solve L x = b in place (b → x), L lower triangular n × n. */
void fc_la_forward(const double *l, double *b, int n);

/** @brief Solve Lᵀ x = b in place (b → x), L lower triangular n × n. */
void fc_la_backward(const double *l, double *b, int n);

/**
 * @brief Eigen-decomposition of the symmetric n × n a by cyclic Jacobi rotations.
 * @param a In: the matrix; out: destroyed (its diagonal holds the eigenvalues).
 * @param values n eigenvalues, ascending.
 * @param vectors n × n, column j the unit eigenvector of values[j].
 */
void fc_la_eigh(double *a, double *values, double *vectors, int n);

/**
 * @brief Inverse of a 3 × 3 matrix.
 * @return 1, or 0 when the determinant is zero or not finite.
 */
int fc_la_inverse3(const double a[3][3], double out[3][3]);

#endif /* FC_LINALG_H */
