/**
 * @file fc_refine.c
 * @brief Maximum-likelihood refinement of the accelerometer model (see fc_accel_refine()).
 */
#include <math.h>
#include <string.h>

#include "fieldcal/fc_accel.h"
#include "fc_linalg.h"

#define P 9
#define MAX_ITERATIONS 100
/* Upper 0.01 quantile of the standard normal, for the χ² test of normfit.fit. */
#define Z_01 2.3263478740408408
/* Largest condition number of the information matrix in correlation form that still counts
 * as full rank (rank.MAX_INFORMATION_CONDITION). */
#define MAX_INFORMATION_CONDITION 1e12

/* M = D⁻¹ in closed form (model.corrections), and the pose's residual, its Jacobian over θ
 * (normfit._batch) and its variance for the noise variance per axis `noise`. */
static double Residual(const double th[P], const float mean[3], const double noise[3],
                       const double g, double jac[P], double *const var)
{
    const double sx = th[3], sy = th[4], sz = th[5], al = th[6], be = th[7], ga = th[8];
    const double m00 = 1.0 / sx, m02 = -al / sz, m10 = -be / sx, m11 = 1.0 / sy;
    const double m12 = (al * be - ga) / sz, m22 = 1.0 / sz;
    const double y0 = mean[0] - th[0], y1 = mean[1] - th[1], y2 = mean[2] - th[2];
    const double z0 = m00 * y0 + m02 * y2, z1 = m10 * y0 + m11 * y1 + m12 * y2, z2 = m22 * y2;
    const double norm = sqrt(z0 * z0 + z1 * z1 + z2 * z2);
    const double u0 = z0 / norm, u1 = z1 / norm, u2 = z2 / norm;
    const double r0 = u0 * m00 + u1 * m10, r1 = u1 * m11, r2 = u0 * m02 + u1 * m12 + u2 * m22;
    jac[0] = -r0;
    jac[1] = -r1;
    jac[2] = -r2;
    jac[3] = -r0 * (z0 + al * z2);
    jac[4] = -r1 * (be * z0 + z1 + ga * z2);
    jac[5] = -r2 * z2;
    jac[6] = -r0 * sx * z2;
    jac[7] = -r1 * sy * z0;
    jac[8] = -r1 * sy * z2;
    *var = r0 * r0 * noise[0] + r1 * r1 * noise[1] + r2 * r2 * noise[2];
    return norm - g;
}

typedef struct {
    double normal[P][P]; /* Jᵀ W J */
    double gradient[P];  /* Jᵀ W r */
    double cost;         /* rᵀ W r */
} Normal;

/* The weighted normal equations at θ; weights given (held during a pass). */
static void Evaluate(const fc_poses *const poses, const double noise[][3], const double g,
                     const double th[P], const double *weight, Normal *const out)
{
    uint32_t i;
    int j, k;
    memset(out, 0, sizeof *out);
    for (i = 0; i < poses->count; i++) {
        double jac[P], var;
        const double r = Residual(th, poses->pose[i].mean, noise[i], g, jac, &var);
        out->cost += weight[i] * r * r;
        for (j = 0; j < P; j++) {
            out->gradient[j] += weight[i] * jac[j] * r;
            for (k = 0; k < P; k++) {
                out->normal[j][k] += weight[i] * jac[j] * jac[k];
            }
        }
    }
}

/* Inverse of the information matrix, or 0 when it fails the rank test (rank.py): its
 * correlation form must factor with a condition number up to MAX_INFORMATION_CONDITION. */
static int Inverse(const double normal[P][P], double inverse[P][P])
{
    double c[P * P], values[P], vectors[P * P], scale[P];
    int i, j, k;
    for (i = 0; i < P; i++) {
        scale[i] = normal[i][i] > 0.0 ? 1.0 / sqrt(normal[i][i]) : 0.0;
        if (scale[i] == 0.0) {
            return 0;
        }
    }
    for (i = 0; i < P; i++) {
        for (j = 0; j < P; j++) {
            c[i * P + j] = normal[i][j] * scale[i] * scale[j];
        }
    }
    fc_la_eigh(c, values, vectors, P);
    if (!(values[0] > values[P - 1] / MAX_INFORMATION_CONDITION)) {
        return 0;
    }
    for (i = 0; i < P; i++) {
        for (j = 0; j < P; j++) {
            double s = 0.0;
            for (k = 0; k < P; k++) {
                s += vectors[i * P + k] * vectors[j * P + k] / values[k];
            }
            inverse[i][j] = s * scale[i] * scale[j];
        }
    }
    return 1;
}

/* Solve (N + λ diag N) x = −b by Cholesky. */
static int Step(const Normal *const n, const double damping, double step[P])
{
    double a[P * P];
    int i, j;
    for (i = 0; i < P; i++) {
        for (j = 0; j < P; j++) {
            a[i * P + j] = n->normal[i][j] + (i == j ? damping * n->normal[i][i] : 0.0);
        }
        step[i] = -n->gradient[i];
    }
    if (!fc_la_cholesky(a, P)) {
        return 0;
    }
    fc_la_forward(a, step, P);
    fc_la_backward(a, step, P);
    return 1;
}

/* The median of v[0..n) (n ≥ 1), sorted in place. */
static double Median(double *const v, const uint32_t n)
{
    uint32_t i, j;
    for (i = 1u; i < n; i++) {
        for (j = i; j > 0u && v[j - 1u] > v[j]; j--) {
            const double t = v[j];
            v[j] = v[j - 1u];
            v[j - 1u] = t;
        }
    }
    return n % 2u ? v[n / 2u] : 0.5 * (v[n / 2u - 1u] + v[n / 2u]);
}

/* Per-sample accel variance per axis pooled over the poses (static.pooled_noise): the median
 * of their batch variances over the median of χ²(ν)/ν, (1 − 2/(9ν))³ at the median ν, of the
 * ordinary poses unless every pose is a noisier hold. */
static double Pooled(const fc_poses *const poses, const int axis)
{
    double v[FC_MAX_POSES], dofs[FC_MAX_POSES], dof, bias;
    uint32_t i, n = 0u, ordinary = 0u;
    for (i = 0; i < poses->count; i++) {
        ordinary += poses->pose[i].own_noise ? 0u : 1u;
    }
    for (i = 0; i < poses->count; i++) {
        if (ordinary > 0u && poses->pose[i].own_noise) {
            continue;
        }
        v[n] = poses->pose[i].var[axis];
        dofs[n++] = poses->pose[i].dof;
    }
    dof = Median(dofs, n);
    bias = 1.0 - 2.0 / (9.0 * (dof > 1.0 ? dof : 1.0));
    return Median(v, n) / (bias * bias * bias);
}

static fc_status Store(const double th[P], const fc_poses *const poses, const double g,
                       fc_accel_fit_f32 *const fit)
{
    double m[3][3] = {{0}}, b[3], sum2 = 0.0, worst = 0.0;
    uint32_t i;
    m[0][0] = 1.0 / th[3];
    m[0][2] = -th[6] / th[5];
    m[1][0] = -th[7] / th[3];
    m[1][1] = 1.0 / th[4];
    m[1][2] = (th[6] * th[7] - th[8]) / th[5];
    m[2][2] = 1.0 / th[5];
    b[0] = th[0];
    b[1] = th[1];
    b[2] = th[2];
    if (fc_accel_model_of((const double(*)[3])m, b, fit) != FC_OK) {
        return FC_ERR_SINGULAR;
    }
    for (i = 0; i < poses->count; i++) {
        double jac[P], var;
        const double zero[3] = {0.0, 0.0, 0.0};
        const double r = Residual(th, poses->pose[i].mean, zero, g, jac, &var);
        sum2 += r * r;
        worst = fabs(r) > worst ? fabs(r) : worst;
    }
    fit->residual_rms = fc_la_to_float(sqrt(sum2 / poses->count));
    fit->residual_max_abs = fc_la_to_float(worst);
    fit->poses = poses->count;
    return FC_OK;
}

fc_status fc_accel_refine(const fc_poses *const poses, const float gravity_m_s2,
                          fc_accel_fit_f32 *const fit)
{
    double th[P], noise[FC_MAX_POSES][3], weight[FC_MAX_POSES], pooled[3], inverse[P][P];
    Normal n, trial_n;
    uint32_t i, iterations = 0u;
    int k, converged = 0;
    const double g = gravity_m_s2;
    if (poses == NULL || fit == NULL) {
        return FC_ERR_NULL;
    }
    if (poses->count > FC_MAX_POSES || !(g > 0.0 && g < 1e30)) {
        return FC_ERR_SETTINGS;
    }
    if (poses->count < 10u) {
        return FC_ERR_TOO_FEW_POSES;
    }
    for (k = 0; k < 3; k++) {
        pooled[k] = Pooled(poses, k);
        if (!(pooled[k] > 0.0)) {
            pooled[k] = 1e-30; /* no scatter at all: equal weights */
        }
        th[k] = fit->bias[k];
        th[3 + k] = fit->scale[k];
    }
    th[6] = fit->alpha;
    th[7] = fit->beta;
    th[8] = fit->gamma;
    for (i = 0; i < poses->count; i++) {
        for (k = 0; k < 3; k++) {
            /* A noisier hold by its own noise, never less than the pooled
             * (static.pose_mean_variance). */
            const double own = poses->pose[i].own_noise ? poses->pose[i].var[k] : 0.0;
            noise[i][k] = (own > pooled[k] ? own : pooled[k]) / poses->pose[i].n;
        }
    }
    while (iterations < MAX_ITERATIONS) {
        double damping = 1e-6;
        int steps = 0;
        for (i = 0; i < poses->count; i++) {
            double jac[P], var;
            (void)Residual(th, poses->pose[i].mean, noise[i], g, jac, &var);
            weight[i] = 1.0 / var;
        }
        Evaluate(poses, (const double(*)[3])noise, g, th, weight, &n);
        while (iterations < MAX_ITERATIONS) {
            double step[P], trial[P];
            int small = 1;
            iterations++;
            if (!Inverse((const double(*)[P])n.normal, inverse)) {
                return FC_ERR_SINGULAR;
            }
            if (!Step(&n, damping, step)) {
                return FC_ERR_SINGULAR;
            }
            /* Converged when the step is a negligible fraction of each standard error. */
            for (k = 0; k < P; k++) {
                small &= fabs(step[k]) <= 1e-4 * sqrt(inverse[k][k]);
            }
            if (small) {
                break;
            }
            for (k = 0; k < P; k++) {
                trial[k] = th[k] + step[k];
            }
            if (trial[3] > 0.0 && trial[4] > 0.0 && trial[5] > 0.0) {
                Evaluate(poses, (const double(*)[3])noise, g, trial, weight, &trial_n);
            } else {
                trial_n.cost = INFINITY;
            }
            if (trial_n.cost <= n.cost) {
                memcpy(th, trial, sizeof th);
                n = trial_n;
                damping = damping / 10.0 > 1e-12 ? damping / 10.0 : 1e-12;
                steps++;
            } else {
                damping *= 10.0;
                if (damping > 1e12) {
                    break;
                }
            }
        }
        if (steps == 0) {
            converged = 1;
            break;
        }
    }
    if (!Inverse((const double(*)[P])n.normal, inverse)) {
        return FC_ERR_SINGULAR;
    }
    if (Store(th, poses, g, fit) != FC_OK) {
        return FC_ERR_SINGULAR;
    }
    {
        const double dof = (double)poses->count - P;
        const double a = 1.0 - 2.0 / (9.0 * dof) + Z_01 * sqrt(2.0 / (9.0 * dof));
        const double inflate = n.cost > dof * a * a * a ? n.cost / dof : 1.0;
        for (k = 0; k < P; k++) {
            const double sigma = sqrt(inverse[k][k] * inflate);
            fit->sigma[k] = fc_la_to_float(sigma);
        }
        fit->birge_ratio = fc_la_to_float(sqrt(n.cost / dof));
    }
    return converged ? FC_OK : FC_ERR_NOT_CONVERGED;
}
