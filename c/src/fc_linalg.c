/**
 * @file fc_linalg.c
 * @brief Small dense linear algebra (see fc_linalg.h).
 */
#include <math.h>

#include "fc_linalg.h"

int fc_la_cholesky(double *a, const int n)
{
    int i, j, k;
    double largest = 0.0;
    for (i = 0; i < n; i++) {
        if (a[i * n + i] > largest) {
            largest = a[i * n + i];
        }
    }
    for (j = 0; j < n; j++) {
        double d = a[j * n + j];
        for (k = 0; k < j; k++) {
            d -= a[j * n + k] * a[j * n + k];
        }
        /* The NaN test is the negated comparison: a NaN pivot fails it too. */
        if (!(d > n * FC_EPS * largest)) {
            return 0;
        }
        d = sqrt(d);
        a[j * n + j] = d;
        for (i = j + 1; i < n; i++) {
            double s = a[i * n + j];
            for (k = 0; k < j; k++) {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
        for (i = 0; i < j; i++) {
            a[i * n + j] = 0.0;
        }
    }
    return 1;
}

void fc_la_forward(const double *l, double *b, const int n)
{
    int i, k;
    for (i = 0; i < n; i++) {
        double s = b[i];
        for (k = 0; k < i; k++) {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

void fc_la_backward(const double *l, double *b, const int n)
{
    int i, k;
    for (i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (k = i + 1; k < n; k++) {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

void fc_la_eigh(double *a, double *values, double *vectors, const int n)
{
    int i, j, p, q, sweep;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            vectors[i * n + j] = (i == j) ? 1.0 : 0.0;
        }
    }
    /* Cyclic Jacobi converges quadratically: 50 sweeps is far beyond what n <= 10 needs. */
    for (sweep = 0; sweep < 50; sweep++) {
        double off = 0.0, diag = 0.0;
        for (p = 0; p < n; p++) {
            diag += a[p * n + p] * a[p * n + p];
            for (q = p + 1; q < n; q++) {
                off += a[p * n + q] * a[p * n + q];
            }
        }
        if (!(off > FC_EPS * FC_EPS * diag * 1e-4)) {
            break;
        }
        for (p = 0; p < n; p++) {
            for (q = p + 1; q < n; q++) {
                const double apq = a[p * n + q];
                double theta, t, c, s;
                if (apq == 0.0) {
                    continue;
                }
                theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                t = 1.0 / (fabs(theta) + sqrt(theta * theta + 1.0));
                if (theta < 0.0) {
                    t = -t;
                }
                c = 1.0 / sqrt(t * t + 1.0);
                s = t * c;
                for (i = 0; i < n; i++) {
                    const double aip = a[i * n + p], aiq = a[i * n + q];
                    a[i * n + p] = c * aip - s * aiq;
                    a[i * n + q] = s * aip + c * aiq;
                }
                for (i = 0; i < n; i++) {
                    const double api = a[p * n + i], aqi = a[q * n + i];
                    a[p * n + i] = c * api - s * aqi;
                    a[q * n + i] = s * api + c * aqi;
                }
                for (i = 0; i < n; i++) {
                    const double vip = vectors[i * n + p], viq = vectors[i * n + q];
                    vectors[i * n + p] = c * vip - s * viq;
                    vectors[i * n + q] = s * vip + c * viq;
                }
            }
        }
    }
    for (i = 0; i < n; i++) {
        values[i] = a[i * n + i];
    }
    /* Sort ascending (insertion sort, columns of vectors alongside). */
    for (i = 1; i < n; i++) {
        for (j = i; j > 0 && values[j - 1] > values[j]; j--) {
            const double tv = values[j];
            values[j] = values[j - 1];
            values[j - 1] = tv;
            for (p = 0; p < n; p++) {
                const double tw = vectors[p * n + j];
                vectors[p * n + j] = vectors[p * n + j - 1];
                vectors[p * n + j - 1] = tw;
            }
        }
    }
}

int fc_la_inverse3(const double a[3][3], double out[3][3])
{
    const double c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1];
    const double c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2];
    const double c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
    const double det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    double inv;
    if (!(fabs(det) > 0.0) || !(fabs(det) < 1e300)) {
        return 0;
    }
    inv = 1.0 / det;
    out[0][0] = c00 * inv;
    out[1][0] = c01 * inv;
    out[2][0] = c02 * inv;
    out[0][1] = (a[0][2] * a[2][1] - a[0][1] * a[2][2]) * inv;
    out[1][1] = (a[0][0] * a[2][2] - a[0][2] * a[2][0]) * inv;
    out[2][1] = (a[0][1] * a[2][0] - a[0][0] * a[2][1]) * inv;
    out[0][2] = (a[0][1] * a[1][2] - a[0][2] * a[1][1]) * inv;
    out[1][2] = (a[0][2] * a[1][0] - a[0][0] * a[1][2]) * inv;
    out[2][2] = (a[0][0] * a[1][1] - a[0][1] * a[1][0]) * inv;
    return 1;
}
