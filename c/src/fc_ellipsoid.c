/**
 * @file fc_ellipsoid.c
 * @brief Li–Griffiths fit and structured factor (see fc_ellipsoid.h).
 */
#include <math.h>
#include <string.h>

#include "fieldcal/fc_ellipsoid.h"
#include "fc_linalg.h"

/* Index of S[j][k], j <= k, in the packed upper triangle of the 10 × 10 moment matrix. */
static int Packed(const int j, const int k)
{
    return j * 10 - j * (j - 1) / 2 + (k - j);
}

static void DesignRow(const double x, const double y, const double z, double d[10])
{
    d[0] = x * x;
    d[1] = y * y;
    d[2] = z * z;
    d[3] = 2 * y * z;
    d[4] = 2 * x * z;
    d[5] = 2 * x * y;
    d[6] = 2 * x;
    d[7] = 2 * y;
    d[8] = 2 * z;
    d[9] = 1.0;
}

fc_status fc_moments_init(fc_moments *const m)
{
    if (m == NULL) {
        return FC_ERR_NULL;
    }
    memset(m, 0, sizeof *m);
    return FC_OK;
}

fc_status fc_moments_add(fc_moments *const m, const float x[3])
{
    double d[10];
    int j, k;
    if (m == NULL || x == NULL) {
        return FC_ERR_NULL;
    }
    for (k = 0; k < 3; k++) {
        if (!((double)x[k] - x[k] == 0.0)) {
            return FC_ERR_NONFINITE;
        }
    }
    if (m->n == 0u) {
        for (k = 0; k < 3; k++) {
            m->ref[k] = x[k];
        }
    }
    DesignRow(x[0] - m->ref[0], x[1] - m->ref[1], x[2] - m->ref[2], d);
    for (j = 0; j < 10; j++) {
        for (k = j; k < 10; k++) {
            m->s[Packed(j, k)] += d[j] * d[k];
        }
    }
    m->n++;
    return FC_OK;
}

/* Design moments of the normalised points u = (x − centre)/radius: S = Σ d dᵀ, d = [x², y²,
 * z², 2yz, 2xz, 2xy, 2x, 2y, 2z, 1], with their mean centre and RMS radius. */
typedef struct {
    double s[10][10];
    double centre[3];
    double radius;
} Moments;

/* From the moments about the first point (y = x − ref) to those of u = (y − mean)/radius: d is
 * a basis of the quadratic polynomials, so d(u) = T d(y) and S_u = T S_y Tᵀ. The first point
 * lies on the ellipsoid, so |y| ≤ 2 radii and no precision is lost to an offset (offset-binary
 * counts sum like centred data). */
static fc_status Normalise(const fc_moments *const acc, Moments *const m)
{
    double sy[10][10], t[10][10], ts[10][10], mean[3], r2 = 0.0, n;
    int i, j, k;
    if (acc->n < 1u) {
        return FC_ERR_TOO_FEW_POSES;
    }
    for (j = 0; j < 10; j++) {
        for (k = j; k < 10; k++) {
            sy[j][k] = sy[k][j] = acc->s[Packed(j, k)];
        }
    }
    n = sy[9][9];
    for (i = 0; i < 3; i++) {
        mean[i] = sy[6 + i][9] / (2.0 * n);
        r2 += sy[i][9] / n - mean[i] * mean[i];
    }
    if (!(r2 > 0.0)) {
        return FC_ERR_DEGENERATE;
    }
    m->radius = sqrt(r2);
    for (i = 0; i < 3; i++) {
        m->centre[i] = acc->ref[i] + mean[i];
    }
    memset(t, 0, sizeof t);
    {
        static const int pair[3][2] = {{1, 2}, {0, 2}, {0, 1}}; /* d[3 + p] = 2 y_a y_b */
        const double s1 = 1.0 / m->radius, s2 = s1 * s1;
        for (i = 0; i < 3; i++) {
            const int a = pair[i][0], b = pair[i][1];
            t[i][i] = s2; /* u_i² = (y_i² − 2 m_i y_i + m_i²)/s² */
            t[i][6 + i] = -mean[i] * s2;
            t[i][9] = mean[i] * mean[i] * s2;
            t[3 + i][3 + i] = s2; /* 2 u_a u_b */
            t[3 + i][6 + b] = -mean[a] * s2;
            t[3 + i][6 + a] = -mean[b] * s2;
            t[3 + i][9] = 2.0 * mean[a] * mean[b] * s2;
            t[6 + i][6 + i] = s1; /* 2 u_i = (2 y_i − 2 m_i)/s */
            t[6 + i][9] = -2.0 * mean[i] * s1;
        }
        t[9][9] = 1.0;
    }
    for (i = 0; i < 10; i++) {
        for (j = 0; j < 10; j++) {
            double v = 0.0;
            for (k = 0; k < 10; k++) {
                v += t[i][k] * sy[k][j];
            }
            ts[i][j] = v;
        }
    }
    for (i = 0; i < 10; i++) {
        for (j = i; j < 10; j++) {
            double v = 0.0;
            for (k = 0; k < 10; k++) {
                v += ts[i][k] * t[j][k];
            }
            m->s[i][j] = m->s[j][i] = v;
        }
    }
    return FC_OK;
}

/* The reduced problem of the quadratic part: M_red = S11 − S12 S22⁻¹ S21 and the map
 * v2 = −S22⁻¹ S21 v1 (the same as Python's projection off span(D2), without an inverse). */
typedef struct {
    double m_red[6][6];
    double l22[4][4];   /* Cholesky factor of S22 */
    double s21[4][6];
} Reduced;

static fc_status Reduce(const Moments *const m, Reduced *const r)
{
    int i, j, k;
    double largest = 0.0;
    for (i = 0; i < 4; i++) {
        for (j = 0; j < 4; j++) {
            r->l22[i][j] = m->s[6 + i][6 + j];
        }
        for (j = 0; j < 6; j++) {
            r->s21[i][j] = m->s[6 + i][j];
        }
        if (r->l22[i][i] > largest) {
            largest = r->l22[i][i];
        }
    }
    if (!fc_la_cholesky(&r->l22[0][0], 4)) {
        return FC_ERR_DEGENERATE;
    }
    /* [x, y, z, 1] of points on a plane or a line is rank-deficient: a pivot of S22 at
     * rounding level (Gram matrices square the design's condition, hence 1e-10, not eps). */
    for (i = 0; i < 4; i++) {
        if (!(r->l22[i][i] * r->l22[i][i] > 1e-10 * largest)) {
            return FC_ERR_DEGENERATE;
        }
    }
    for (j = 0; j < 6; j++) {
        double col[4];
        for (i = 0; i < 4; i++) {
            col[i] = r->s21[i][j];
        }
        fc_la_forward(&r->l22[0][0], col, 4); /* L⁻¹ S21[:, j] */
        for (i = 0; i < 4; i++) {
            r->s21[i][j] = col[i];
        }
    }
    for (i = 0; i < 6; i++) {
        for (j = 0; j < 6; j++) {
            double s = m->s[i][j];
            for (k = 0; k < 4; k++) {
                s -= r->s21[k][i] * r->s21[k][j];
            }
            r->m_red[i][j] = s;
        }
    }
    return FC_OK;
}

/* C₁(k) with v₁ᵀC₁v₁ = kJ − I² (METHODS §2). */
static void Constraint(const double k, double c1[6][6])
{
    const double t = k / 2.0 - 1.0;
    int i, j;
    memset(c1, 0, 36 * sizeof(double));
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            c1[i][j] = (i == j) ? -1.0 : t;
        }
        c1[3 + i][3 + i] = -k;
    }
}

/* b = L⁻¹ C L⁻ᵀ (symmetrised) for the lower triangular L; C is overwritten. */
static void Whiten(const double l[6][6], double c[6][6], double b[6][6])
{
    int i, j;
    for (j = 0; j < 6; j++) { /* columns of L⁻¹ C */
        double col[6];
        for (i = 0; i < 6; i++) {
            col[i] = c[i][j];
        }
        fc_la_forward(&l[0][0], col, 6);
        for (i = 0; i < 6; i++) {
            b[i][j] = col[i];
        }
    }
    for (i = 0; i < 6; i++) { /* (L⁻¹ (L⁻¹ C)ᵀ)ᵀ = L⁻¹ C L⁻ᵀ, C symmetric */
        double row[6];
        for (j = 0; j < 6; j++) {
            row[j] = b[i][j];
        }
        fc_la_forward(&l[0][0], row, 6);
        for (j = 0; j < 6; j++) {
            c[j][i] = row[j];
        }
    }
    for (i = 0; i < 6; i++) {
        for (j = 0; j < 6; j++) {
            b[i][j] = 0.5 * (c[i][j] + c[j][i]);
        }
    }
}

/* Quadric of the normalised points for constraint parameter k: the eigenvector of the unique
 * positive μ of C₁ v = μ M_red v, by Cholesky M_red = L Lᵀ and Jacobi on L⁻¹ C₁ L⁻ᵀ. */
static fc_status SolveNormalised(const Reduced *const r, const double k, fc_quadric *const q)
{
    double l[6][6], c1[6][6], b[6][6], values[6], vectors[6][6], v1[6], v2[4], norm = 0.0;
    int i, j;
    memcpy(l, r->m_red, sizeof l);
    if (!fc_la_cholesky(&l[0][0], 6)) {
        /* Noise-free points make M_red singular (Python then solves C₁⁻¹ M_red v = λ v): a
         * ridge at 1e-12 of its trace makes it definite and moves the null vector by ~1e-12. */
        double trace = 0.0;
        memcpy(l, r->m_red, sizeof l);
        for (i = 0; i < 6; i++) {
            trace += l[i][i];
        }
        for (i = 0; i < 6; i++) {
            l[i][i] += 1e-12 * trace + 1e-300;
        }
        if (!fc_la_cholesky(&l[0][0], 6)) {
            return FC_ERR_NOT_ELLIPSOID;
        }
    }
    Constraint(k, c1);
    Whiten((const double(*)[6])l, c1, b);
    fc_la_eigh(&b[0][0], values, &vectors[0][0], 6);
    if (!(values[5] > 0.0)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    for (i = 0; i < 6; i++) {
        v1[i] = vectors[i][5];
    }
    fc_la_backward(&l[0][0], v1, 6); /* v₁ = L⁻ᵀ w */
    Constraint(k, c1);
    for (i = 0; i < 6; i++) {
        for (j = 0; j < 6; j++) {
            norm += v1[i] * c1[i][j] * v1[j];
        }
    }
    if (!(norm > 0.0)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    norm = sqrt(norm);
    for (i = 0; i < 6; i++) {
        v1[i] /= norm;
    }
    for (i = 0; i < 4; i++) { /* v₂ = −S22⁻¹ S21 v₁ = −L22⁻ᵀ (L22⁻¹ S21) v₁ */
        double s = 0.0;
        for (j = 0; j < 6; j++) {
            s += r->s21[i][j] * v1[j];
        }
        v2[i] = -s;
    }
    fc_la_backward(&r->l22[0][0], v2, 4);
    q->a[0][0] = v1[0];
    q->a[1][1] = v1[1];
    q->a[2][2] = v1[2];
    q->a[1][2] = q->a[2][1] = v1[3];
    q->a[0][2] = q->a[2][0] = v1[4];
    q->a[0][1] = q->a[1][0] = v1[5];
    q->p[0] = v2[0];
    q->p[1] = v2[1];
    q->p[2] = v2[2];
    q->h = v2[3];
    q->k = k;
    return FC_OK;
}

fc_status fc_ellipsoid_of(const fc_quadric *const q, fc_ellipsoid *const out)
{
    double a[3][3], inv[3][3], values[3], vectors[3][3], g[3], k = 0.0, limit, big;
    int i, j;
    if (q == NULL || out == NULL) {
        return FC_ERR_NULL;
    }
    memcpy(a, q->a, sizeof a);
    fc_la_eigh(&a[0][0], values, &vectors[0][0], 3);
    big = fabs(values[0]) > fabs(values[2]) ? fabs(values[0]) : fabs(values[2]);
    limit = 3 * FC_EPS * big;
    /* A singular A is a cylinder or a paraboloid, whose centre and shape do not exist. */
    if (!((values[0] > limit) || (values[2] < -limit)) || !(big < 1e300)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    if (!fc_la_inverse3(q->a, inv)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    for (i = 0; i < 3; i++) {
        g[i] = 0.0;
        for (j = 0; j < 3; j++) {
            g[i] += inv[i][j] * q->p[j];
        }
        k += q->p[i] * g[i];
    }
    k -= q->h;
    for (i = 0; i < 3; i++) {
        out->centre[i] = -g[i];
        for (j = 0; j < 3; j++) {
            out->shape[i][j] = q->a[i][j] / k;
        }
    }
    memcpy(a, out->shape, sizeof a);
    fc_la_eigh(&a[0][0], values, &vectors[0][0], 3);
    if (!(values[0] > 0.0) || !(values[2] < 1e300)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    return FC_OK;
}

static double AxisRatio(const fc_ellipsoid *const e)
{
    double a[3][3], values[3], vectors[3][3];
    memcpy(a, e->shape, sizeof a);
    fc_la_eigh(&a[0][0], values, &vectors[0][0], 3);
    return sqrt(values[2] / values[0]);
}

static int IsEllipsoid(const fc_status status, const fc_quadric *const q)
{
    fc_ellipsoid e;
    return status == FC_OK && fc_ellipsoid_of(q, &e) == FC_OK;
}

/* Largest k (≥ 4) whose solution is still an ellipsoid, by doubling then bisection
 * (ellipsoid._search_k). */
static void SearchK(const Reduced *const r, fc_quadric *const best)
{
    double low = 4.0, high = 8.0;
    fc_quadric trial;
    int i;
    while (high < 1e6) {
        if (!IsEllipsoid(SolveNormalised(r, high, &trial), &trial)) {
            break;
        }
        *best = trial;
        low = high;
        high *= 2.0;
    }
    if (high >= 1e6) {
        return;
    }
    for (i = 0; i < 30; i++) {
        const double middle = 0.5 * (low + high);
        if (IsEllipsoid(SolveNormalised(r, middle, &trial), &trial)) {
            *best = trial;
            low = middle;
        } else {
            high = middle;
        }
    }
}

/* Quadric in u = (x − c)/s → quadric in x (ellipsoid._denormalise). */
static void Denormalise(const fc_quadric *const u, const double c[3], const double s,
                        fc_quadric *const x)
{
    int i, j;
    double h = u->h;
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            x->a[i][j] = u->a[i][j] / (s * s);
        }
    }
    for (i = 0; i < 3; i++) {
        double ac = 0.0;
        for (j = 0; j < 3; j++) {
            ac += x->a[i][j] * c[j];
            h += c[i] * u->a[i][j] * c[j] / (s * s);
        }
        x->p[i] = u->p[i] / s - ac;
        h -= 2.0 * u->p[i] * c[i] / s;
    }
    x->h = h;
    x->k = u->k;
}

fc_status fc_ellipsoid_solve(const fc_moments *const acc, fc_quadric *const out)
{
    Moments m;
    Reduced r;
    fc_quadric q;
    fc_ellipsoid e;
    fc_status status;
    if (acc == NULL || out == NULL) {
        return FC_ERR_NULL;
    }
    if (acc->n < FC_ELLIPSOID_MIN_POINTS) {
        return FC_ERR_TOO_FEW_POSES;
    }
    status = Normalise(acc, &m);
    if (status == FC_OK) {
        status = Reduce(&m, &r);
    }
    if (status == FC_OK) {
        status = SolveNormalised(&r, 4.0, &q);
    }
    if (status == FC_OK) {
        status = fc_ellipsoid_of(&q, &e);
    }
    if (status != FC_OK) {
        return status;
    }
    if (AxisRatio(&e) > 1.8) {
        SearchK(&r, &q);
    }
    Denormalise(&q, m.centre, m.radius, out);
    return FC_OK;
}

fc_status fc_ellipsoid_fit(const float *points, const size_t stride, const uint32_t n,
                           fc_quadric *const out)
{
    fc_moments acc;
    uint32_t i;
    if (points == NULL || out == NULL) {
        return FC_ERR_NULL;
    }
    if (stride < 3) {
        return FC_ERR_SETTINGS;
    }
    fc_moments_init(&acc);
    for (i = 0; i < n; i++) {
        const fc_status status = fc_moments_add(&acc, points + i * stride);
        if (status != FC_OK) {
            return status;
        }
    }
    return fc_ellipsoid_solve(&acc, out);
}

fc_status fc_structured_factor(const double shape[3][3], double e[3][3])
{
    double a[3][3], values[3], vectors[3][3], e11, e13, e21, e22, e23, e33;
    if (shape == NULL || e == NULL) {
        return FC_ERR_NULL;
    }
    memcpy(a, shape, sizeof a);
    fc_la_eigh(&a[0][0], values, &vectors[0][0], 3);
    if (!(values[0] > 3 * FC_EPS * fabs(values[2]))) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    /* Upper Cholesky of P F P (P the x↔y swap), read back through P (METHODS §1). */
    e22 = sqrt(shape[1][1]);
    e21 = shape[0][1] / e22;
    e23 = shape[1][2] / e22;
    e11 = shape[0][0] - e21 * e21;
    if (!(e11 > 0.0)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    e11 = sqrt(e11);
    e13 = (shape[0][2] - e21 * e23) / e11;
    e33 = shape[2][2] - e13 * e13 - e23 * e23;
    if (!(e33 > 0.0)) {
        return FC_ERR_NOT_ELLIPSOID;
    }
    e33 = sqrt(e33);
    e[0][0] = e11;
    e[0][1] = 0.0;
    e[0][2] = e13;
    e[1][0] = e21;
    e[1][1] = e22;
    e[1][2] = e23;
    e[2][0] = 0.0;
    e[2][1] = 0.0;
    e[2][2] = e33;
    return FC_OK;
}
