/**
 * @file fc_coverage.c
 * @brief Pose coverage (see fc_coverage.h); thresholds of coverage.py.
 */
#include <math.h>
#include <string.h>

#include "fieldcal/fc_accel.h"
#include "fieldcal/fc_coverage.h"
#include "fc_linalg.h"

#define GOOD_BELOW 5.0
#define REFUSE_ABOVE 20.0
#define MIN_POSES_FULL 12u
/* A richer centre model only when the previous one's directions give cond(H) under twice
 * the refusal limit (coverage._RICHER_MODEL_BELOW). */
#define RICHER_MODEL_BELOW (2.0 * REFUSE_ABOVE)
/* cos 20°: a canonical orientation within 20° of a held direction is held. */
#define HELD_COS 0.93969262078590843
/* Above this cond(H) (λmax/λmin of HᵀH above 1e14, rounding level) the poses do not observe
 * every parameter: Python's inf. */
#define UNOBSERVABLE 1e7

const char *const fc_canonical_names[FC_CANONICAL_COUNT] = {
    "+X up", "-X up", "+Y up", "-Y up", "+Z up", "-Z up",
    "corner +X+Y+Z up", "corner +X+Y-Z up", "corner +X-Y+Z up", "corner +X-Y-Z up",
    "corner -X+Y+Z up", "corner -X+Y-Z up", "corner -X-Y+Z up", "corner -X-Y-Z up",
};

#define C3 0.57735026918962576f
const float fc_canonical_up[FC_CANONICAL_COUNT][3] = {
    {1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1},
    {C3, C3, C3}, {C3, C3, -C3}, {C3, -C3, C3}, {C3, -C3, -C3},
    {-C3, C3, C3}, {-C3, C3, -C3}, {-C3, -C3, C3}, {-C3, -C3, -C3},
};

/* RMS of each column of h(û) for û uniform on the sphere: 1/3, 1/5, 1/15 (coverage.py). */
static void Row(const double u[3], const int columns, double h[9])
{
    static const double rms[9] = {0.57735026918962576, 0.57735026918962576,
                                  0.57735026918962576, 0.44721359549995794,
                                  0.44721359549995794, 0.44721359549995794,
                                  0.25819888974716112, 0.25819888974716112,
                                  0.25819888974716112};
    const double v[9] = {u[0], u[1], u[2], u[0] * u[0], u[1] * u[1], u[2] * u[2],
                         u[0] * u[2], u[0] * u[1], u[1] * u[2]};
    int k;
    for (k = 0; k < columns; k++) {
        h[k] = v[k] / rms[k];
    }
}

/* Gram matrix HᵀH of directions, columns ≤ 9. */
typedef struct {
    double g[9][9];
    int columns;
} Gram;

static void GramAdd(Gram *const gram, const double u[3])
{
    double h[9];
    int i, j;
    Row(u, gram->columns, h);
    for (i = 0; i < gram->columns; i++) {
        for (j = 0; j < gram->columns; j++) {
            gram->g[i][j] += h[i] * h[j];
        }
    }
}

/* cond(H) = sqrt(λmax/λmin) of HᵀH; UNOBSERVABLE-or-more when it is rank-deficient. */
static double Condition(const Gram *const gram, const uint32_t rows)
{
    double a[81], values[9], vectors[81];
    const int n = gram->columns;
    int i, j;
    if (rows < (uint32_t)n) {
        return INFINITY;
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            a[i * n + j] = gram->g[i][j];
        }
    }
    fc_la_eigh(a, values, vectors, n);
    if (!(values[0] > values[n - 1] / (UNOBSERVABLE * UNOBSERVABLE))) {
        return INFINITY;
    }
    return sqrt(values[n - 1] / values[0]);
}

/* Unit direction of M (y − c); zero for a mean on the centre. */
static void Direction(const double m[3][3], const double c[3], const float y[3], double u[3])
{
    double norm = 0.0;
    int i;
    for (i = 0; i < 3; i++) {
        u[i] = m[i][0] * (y[0] - c[0]) + m[i][1] * (y[1] - c[1]) + m[i][2] * (y[2] - c[2]);
        norm += u[i] * u[i];
    }
    norm = sqrt(norm);
    for (i = 0; i < 3; i++) {
        u[i] = norm > 0.0 ? u[i] / norm : 0.0;
    }
}

static double ConditionAbout(const fc_poses *const poses, const double m[3][3],
                             const double c[3], const int columns)
{
    Gram gram;
    double u[3];
    uint32_t i;
    memset(&gram, 0, sizeof gram);
    gram.columns = columns;
    for (i = 0; i < poses->count; i++) {
        Direction(m, c, poses->pose[i].mean, u);
        GramAdd(&gram, u);
    }
    return Condition(&gram, poses->count);
}

/* Solve the normal equations of a small least-squares problem in place; 0 when singular. */
static int SolveNormal(double *a, double *b, const int n)
{
    if (!fc_la_cholesky(a, n)) {
        return 0;
    }
    fc_la_forward(a, b, n);
    fc_la_backward(a, b, n);
    return 1;
}

/* The sphere's centre (coverage._sphere): 2 uᵀc' + e = |u|² by least squares on the means
 * about their mean over their RMS radius; the poses' mean when undetermined. */
static void SphereCentre(const fc_poses *const poses, const double mid[3], const double spread,
                         double c[3])
{
    double a[16] = {0}, b[4] = {0};
    uint32_t i;
    int j, k;
    for (i = 0; i < poses->count; i++) {
        double u[4], r = 0.0;
        for (k = 0; k < 3; k++) {
            u[k] = (poses->pose[i].mean[k] - mid[k]) / spread;
            r += u[k] * u[k];
            u[k] *= 2.0;
        }
        u[3] = 1.0;
        for (j = 0; j < 4; j++) {
            b[j] += u[j] * r;
            for (k = 0; k < 4; k++) {
                a[j * 4 + k] += u[j] * u[k];
            }
        }
    }
    for (k = 0; k < 3; k++) {
        c[k] = mid[k];
    }
    if (poses->count >= 4 && SolveNormal(a, b, 4)) {
        for (k = 0; k < 3; k++) {
            c[k] = mid[k] + spread * b[k];
        }
    }
}

/* The axis-aligned ellipsoid a x² + b y² + c z² + 2pᵀx = 1 (normfit.closed_form_bias_scale):
 * its centre and a diagonal M ∝ 1/S; 0 when it is not an ellipsoid. */
static int AxisAligned(const fc_poses *const poses, const double mid[3], const double spread,
                       double m[3][3], double c[3])
{
    double a[36] = {0}, b[6] = {0};
    uint32_t i;
    int j, k;
    for (i = 0; i < poses->count; i++) {
        double u[6];
        for (k = 0; k < 3; k++) {
            const double x = (poses->pose[i].mean[k] - mid[k]) / spread;
            u[k] = x * x;
            u[3 + k] = 2.0 * x;
        }
        for (j = 0; j < 6; j++) {
            b[j] += u[j];
            for (k = 0; k < 6; k++) {
                a[j * 6 + k] += u[j] * u[k];
            }
        }
    }
    if (!SolveNormal(a, b, 6) || !(b[0] > 0.0 && b[1] > 0.0 && b[2] > 0.0)) {
        return 0;
    }
    for (k = 0; k < 3; k++) {
        c[k] = mid[k] - spread * b[3 + k] / b[k];
        m[k][k] = sqrt(b[k]); /* ∝ 1/S: the direction ignores the common factor */
    }
    return 1;
}

/* coverage.estimate_centre: the sphere, then the axis-aligned ellipsoid, then Li–Griffiths,
 * each when the previous one's directions observe it (cond(H) < RICHER_MODEL_BELOW). */
static void EstimateCentre(const fc_poses *const poses, double m[3][3], double c[3])
{
    double mid[3] = {0, 0, 0}, spread = 0.0, factor[3][3];
    uint32_t i;
    int k;
    const uint32_t n = poses->count;
    fc_quadric q;
    fc_ellipsoid e;
    memset(m, 0, 9 * sizeof(double));
    m[0][0] = m[1][1] = m[2][2] = 1.0;
    for (i = 0; i < n; i++) {
        for (k = 0; k < 3; k++) {
            mid[k] += poses->pose[i].mean[k] / (double)n;
        }
    }
    for (i = 0; i < n; i++) {
        for (k = 0; k < 3; k++) {
            const double d = poses->pose[i].mean[k] - mid[k];
            spread += d * d / n;
        }
    }
    spread = spread > 0.0 ? sqrt(spread) : 1.0;
    SphereCentre(poses, mid, spread, c);
    if (n < 7 || !(ConditionAbout(poses, (const double(*)[3])m, c, 6) < RICHER_MODEL_BELOW)
        || !AxisAligned(poses, mid, spread, m, c)) {
        return;
    }
    if (n < 10 || !(ConditionAbout(poses, (const double(*)[3])m, c, 9) < RICHER_MODEL_BELOW)) {
        return;
    }
    if (fc_ellipsoid_fit(poses->pose[0].mean, sizeof(fc_pose_f32) / sizeof(float), n, &q)
            != FC_OK
        || fc_ellipsoid_of(&q, &e) != FC_OK
        || fc_structured_factor((const double(*)[3])e.shape, factor) != FC_OK) {
        return;
    }
    memcpy(m, factor, sizeof factor);
    memcpy(c, e.centre, sizeof e.centre);
}

/* coverage.suggest: greedy on cond(H) over the canonical orientations not yet held. */
static void Suggest(const double (*held)[3], const uint32_t count, fc_coverage *const out)
{
    Gram base;
    double current[FC_MAX_POSES + FC_ADVICE_MAX][3];
    uint32_t rows = 0, i;
    int chosen[FC_CANONICAL_COUNT] = {0}, step, c;
    memset(&base, 0, sizeof base);
    base.columns = 9;
    for (i = 0; i < count; i++) {
        memcpy(current[rows++], held[i], sizeof current[0]);
        GramAdd(&base, held[i]);
    }
    out->advice_count = 0;
    for (step = 0; step < FC_ADVICE_MAX; step++) {
        int best = -1;
        double best_score = INFINITY;
        for (c = 0; c < FC_CANONICAL_COUNT; c++) {
            const double u[3] = {fc_canonical_up[c][0], fc_canonical_up[c][1],
                                 fc_canonical_up[c][2]};
            double largest = -2.0, score;
            Gram trial;
            if (chosen[c]) {
                continue;
            }
            for (i = 0; i < rows; i++) {
                const double d = current[i][0] * u[0] + current[i][1] * u[1]
                                 + current[i][2] * u[2];
                largest = d > largest ? d : largest;
            }
            if (rows > 0 && largest > HELD_COS) {
                continue; /* already held */
            }
            trial = base;
            GramAdd(&trial, u);
            score = Condition(&trial, rows + 1u);
            if (score == INFINITY) {
                /* Unobservable either way: the orientation farthest from every held one,
                 * 1e12 − its smallest angle (arccos through atan2). */
                const double d = largest > 1.0 ? 1.0 : (largest < -1.0 ? -1.0 : largest);
                score = 1e12 - (rows > 0 ? atan2(sqrt(1.0 - d * d), d) : 0.0);
            }
            if (score < best_score) {
                best = c;
                best_score = score;
            }
        }
        if (best < 0) {
            break;
        }
        chosen[best] = 1;
        out->advice[out->advice_count++] = (uint8_t)best;
        {
            const double u[3] = {fc_canonical_up[best][0], fc_canonical_up[best][1],
                                 fc_canonical_up[best][2]};
            memcpy(current[rows++], u, sizeof u);
            GramAdd(&base, u);
        }
    }
}

fc_status fc_coverage_assess(const fc_poses *const poses, fc_coverage *const out)
{
    double m[3][3], c[3], held[FC_MAX_POSES][3], cond;
    Gram gram;
    uint32_t i, nheld = 0, octants = 0;
    int k;
    if (poses == NULL || out == NULL) {
        return FC_ERR_NULL;
    }
    if (poses->count > FC_MAX_POSES) {
        return FC_ERR_SETTINGS;
    }
    for (i = 0; i < poses->count; i++) {
        for (k = 0; k < 3; k++) {
            if (!((double)poses->pose[i].mean[k] - poses->pose[i].mean[k] == 0.0)) {
                return FC_ERR_NONFINITE;
            }
        }
    }
    memset(out, 0, sizeof *out);
    out->poses = poses->count;
    EstimateCentre(poses, m, c);
    memset(&gram, 0, sizeof gram);
    gram.columns = 9;
    for (i = 0; i < poses->count; i++) {
        double u[3];
        Direction((const double(*)[3])m, c, poses->pose[i].mean, u);
        GramAdd(&gram, u);
        if (u[0] != 0.0 || u[1] != 0.0 || u[2] != 0.0) {
            /* A component within rounding of zero counts as negative (coverage.assess). */
            octants |= 1u << ((u[0] > 1e-9) * 4 + (u[1] > 1e-9) * 2 + (u[2] > 1e-9));
            memcpy(held[nheld++], u, sizeof u);
        }
    }
    cond = Condition(&gram, poses->count);
    for (k = 0; k < 8; k++) {
        out->octants += (octants >> k) & 1u;
    }
    out->condition_number = fc_la_to_float(cond);
    if (poses->count < MIN_POSES_FULL || !(cond <= REFUSE_ABOVE)) {
        out->verdict = FC_VERDICT_INSUFFICIENT;
    } else {
        out->verdict = cond >= GOOD_BELOW ? FC_VERDICT_MARGINAL : FC_VERDICT_GOOD;
    }
    for (k = 0; k < 3; k++) {
        out->centre[k] = fc_la_to_float(c[k]);
    }
    if (out->verdict != FC_VERDICT_GOOD) {
        Suggest((const double(*)[3])held, nheld, out);
    }
    return FC_OK;
}
