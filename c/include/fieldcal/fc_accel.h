/**
 * @file fc_accel.h
 * @brief Accelerometer calibration from static pose means: the closed form of
 * src/fieldcal/normfit.py (Li–Griffiths, normalised quadric, structured factor) and the SPEC
 * model (bias, scales, three angles).
 */
#ifndef FC_ACCEL_H
#define FC_ACCEL_H

#include "fc_cal.h"
#include "fc_config.h"
#include "fc_ellipsoid.h"
#include "fc_poses.h"
#include "fc_status.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * The SPEC accel model raw = D a + b, D = diag(S) C, C = [[1,0,α],[β,1,γ],[0,0,1]], with its
 * correction M = D⁻¹ and the norm error on the fitted poses.
 */
typedef struct {
    fc_triad_cal_f32 cal; /* correction: M (m/s² per raw unit) and b (raw units) */
    float bias[3];        /* b, raw units */
    float scale[3];       /* Sx, Sy, Sz, raw units per m/s² */
    float alpha;          /* C[0][2], rad */
    float beta;           /* C[1][0], rad */
    float gamma;          /* C[1][2], rad */
    float residual_rms;   /* RMS of |M (mean − b)| − g over the poses, m/s² */
    float residual_max_abs; /* largest |M (mean − b)| − g, m/s² */
    uint32_t poses;       /* poses fitted */
    /* 1σ of [bx, by, bz, Sx, Sy, Sz, α, β, γ] (raw units, raw units per m/s², rad) after
     * fc_accel_refine(); 0 after the closed form */
    float sigma[9];
    float birge_ratio;    /* sqrt(χ²/dof) of the refinement; 0 after the closed form */
} fc_accel_fit_f32;

/**
 * @brief Closed-form full model from pose means (normfit.closed_form): no initial guess.
 * Work space: about 3 KB of stack, no heap.
 * @param poses At least FC_ELLIPSOID_MIN_POINTS poses; their means, raw units.
 * @param gravity_m_s2 Local gravity, m/s².
 * @param out The model.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_SETTINGS (gravity not positive and finite);
 * FC_ERR_TOO_FEW_POSES; FC_ERR_NONFINITE; FC_ERR_DEGENERATE; FC_ERR_NOT_ELLIPSOID.
 */
fc_status fc_accel_closed_form(const fc_poses *poses, float gravity_m_s2,
                               fc_accel_fit_f32 *out);

/**
 * @brief Closed-form model from a fitted quadric (normfit.closed_form after ellipsoid.fit): for
 * points streamed into fc_moments (one sample per orientation, no pose store). Residuals are
 * left 0 (they need the points again).
 * @param m Out: M in double, m/s² per raw unit.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_SETTINGS; FC_ERR_NOT_ELLIPSOID.
 */
fc_status fc_accel_from_quadric(const fc_quadric *q, float gravity_m_s2, fc_accel_fit_f32 *out,
                                double m[3][3]);

#if FC_WITH_REFINE
/**
 * @brief Maximum-likelihood refinement of the norm residual (normfit.refine): Levenberg–
 * Marquardt on r_i = |M (mean_i − b)| − g weighted by 1/var(r_i), the weights held during a
 * pass and updated between passes, started from `fit` (the closed form). Each pose mean's
 * variance is the per-axis per-sample noise over its sample count: for an ordinary pose the
 * noise pooled over the ordinary poses (static.pooled_noise: the median of their var, the
 * batch variance, over the χ² median (1 − 2/(9ν))³ at their median dof ν), for a noisier hold
 * (own_noise) its own var, never less than the pooled (static.pose_mean_variance). The
 * covariance is the inverse Fisher information, scaled by χ²/dof when the χ² test
 * fails at p = 0.01 (normfit.fit). Work space: about 2 KB of stack, no heap.
 * @param fit In: the start (fc_accel_closed_form()); out: the refined model, residuals, sigma.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_SETTINGS; FC_ERR_TOO_FEW_POSES; FC_ERR_SINGULAR (the poses
 * cannot determine the model); FC_ERR_NOT_CONVERGED (100 iterations: fit holds the last
 * estimate).
 */
fc_status fc_accel_refine(const fc_poses *poses, float gravity_m_s2, fc_accel_fit_f32 *fit);
#endif

/**
 * @brief The model from a correction M with the zero pattern (AccelModel.from_correction):
 * D = M⁻¹, S = diag(D), α = D₀₂/D₀₀, β = D₁₀/D₁₁, γ = D₁₂/D₁₁.
 * @return FC_OK, or FC_ERR_NOT_ELLIPSOID when M is singular or its diagonal not positive.
 */
fc_status fc_accel_model_of(const double m[3][3], const double b[3], fc_accel_fit_f32 *out);

#ifdef __cplusplus
}
#endif

#endif /* FC_ACCEL_H */
