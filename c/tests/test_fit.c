/* The closed form recovers a known model from exact and from offset points. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "fieldcal/fieldcal.h"

/* 6 faces + 8 corners of the unit cube, directions. */
static void Directions(double u[14][3])
{
    int i, k, row = 0;
    for (k = 0; k < 3; k++) {
        for (i = -1; i <= 1; i += 2) {
            u[row][0] = u[row][1] = u[row][2] = 0.0;
            u[row][k] = i;
            row++;
        }
    }
    for (i = 0; i < 8; i++) {
        u[row][0] = (i & 1 ? 1.0 : -1.0) / sqrt(3.0);
        u[row][1] = (i & 2 ? 1.0 : -1.0) / sqrt(3.0);
        u[row][2] = (i & 4 ? 1.0 : -1.0) / sqrt(3.0);
        row++;
    }
}

/* raw = D a + b for |a| = g, D = diag(S) C. */
static void Poses(fc_poses *const poses, const double b[3], const double s[3], const double al,
                  const double be, const double ga)
{
    double u[14][3];
    const double g = 9.80665;
    int i;
    Directions(u);
    poses->count = 14;
    for (i = 0; i < 14; i++) {
        const double a[3] = {g * u[i][0], g * u[i][1], g * u[i][2]};
        poses->pose[i].mean[0] = (float)(s[0] * (a[0] + al * a[2]) + b[0]);
        poses->pose[i].mean[1] = (float)(s[1] * (be * a[0] + a[1] + ga * a[2]) + b[1]);
        poses->pose[i].mean[2] = (float)(s[2] * a[2] + b[2]);
        poses->pose[i].n = 100;
    }
}

static void recovers_a_known_model(void **state)
{
    const double b[3] = {0.1, -0.2, 0.15}, s[3] = {1.01, 0.98, 1.02};
    fc_poses poses;
    fc_accel_fit_f32 fit;
    (void)state;
    Poses(&poses, b, s, 0.01, -0.02, 0.005);
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &fit), FC_OK);
    assert_true(fabs(fit.bias[0] - b[0]) < 1e-5 && fabs(fit.bias[2] - b[2]) < 1e-5);
    assert_true(fabs(fit.scale[1] - s[1]) < 1e-5 && fabs(fit.alpha - 0.01) < 1e-5);
    assert_true(fabs(fit.beta + 0.02) < 1e-5 && fabs(fit.gamma - 0.005) < 1e-5);
    assert_true(fit.residual_max_abs < 1e-4f);
    assert_true(fit.cal.m[0][1] == 0.0f && fit.cal.m[2][0] == 0.0f && fit.cal.m[2][1] == 0.0f);
}

static void offset_binary_counts_work(void **state)
{
    /* 16-bit unsigned part: 2048 counts per g about mid-scale 32768. */
    const double b[3] = {32768.0 + 40.0, 32768.0 - 25.0, 32768.0 + 7.0};
    const double s[3] = {2048.0 / 9.80665 * 1.01, 2048.0 / 9.80665 * 0.99, 2048.0 / 9.80665};
    fc_poses poses;
    fc_accel_fit_f32 fit;
    (void)state;
    Poses(&poses, b, s, 0.003, 0.002, -0.004);
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &fit), FC_OK);
    assert_true(fabs(fit.bias[0] - b[0]) < 0.02 && fabs(fit.bias[1] - b[1]) < 0.02);
    assert_true(fabs(fit.scale[0] / s[0] - 1.0) < 1e-5 && fabs(fit.gamma + 0.004) < 1e-5);
}

static void bad_pose_sets_are_refused(void **state)
{
    const double b[3] = {0, 0, 0}, s[3] = {1, 1, 1};
    fc_poses poses;
    fc_accel_fit_f32 fit;
    int i;
    (void)state;
    Poses(&poses, b, s, 0, 0, 0);
    poses.count = 9;
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &fit), FC_ERR_TOO_FEW_POSES);
    poses.count = 14;
    assert_int_equal(fc_accel_closed_form(&poses, -1.0f, &fit), FC_ERR_SETTINGS);
    assert_int_equal(fc_accel_closed_form(NULL, 9.8f, &fit), FC_ERR_NULL);
    poses.pose[3].mean[1] = NAN;
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &fit), FC_ERR_NONFINITE);
    for (i = 0; i < 14; i++) { /* all on the plane z = 0 */
        poses.pose[i].mean[0] = (float)cos(i);
        poses.pose[i].mean[1] = (float)sin(i);
        poses.pose[i].mean[2] = 0.0f;
    }
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &fit), FC_ERR_DEGENERATE);
    for (i = 0; i < 14; i++) {
        poses.pose[i].mean[0] = poses.pose[i].mean[1] = poses.pose[i].mean[2] = 1.0f;
    }
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &fit), FC_ERR_DEGENERATE);
}

static void structured_factor_has_the_pattern(void **state)
{
    const double f[3][3] = {{1.1, 0.05, 0.02}, {0.05, 0.9, -0.03}, {0.02, -0.03, 1.05}};
    const double bad[3][3] = {{1, 0, 0}, {0, -1, 0}, {0, 0, 1}};
    double e[3][3];
    int i, j, k;
    (void)state;
    assert_int_equal(fc_structured_factor(f, e), FC_OK);
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            double s = 0.0;
            for (k = 0; k < 3; k++) {
                s += e[k][i] * e[k][j];
            }
            assert_true(fabs(s - f[i][j]) < 1e-14);
        }
    }
    assert_true(e[0][1] == 0.0 && e[2][0] == 0.0 && e[2][1] == 0.0);
    assert_int_equal(fc_structured_factor(bad, e), FC_ERR_NOT_ELLIPSOID);
}

/* Noisy pose means (a fixed pattern of ±σ): the refinement moves little from the closed form,
 * lowers nothing it should not, and reports σ of the size the noise implies. */
static void refinement_recovers_and_reports_sigma(void **state)
{
    const double b[3] = {0.1, -0.2, 0.15}, s[3] = {1.01, 0.98, 1.02};
    fc_poses poses;
    fc_accel_fit_f32 fit, start;
    int i, k;
    (void)state;
    Poses(&poses, b, s, 0.01, -0.02, 0.005);
    for (i = 0; i < 14; i++) {
        for (k = 0; k < 3; k++) {
            poses.pose[i].mean[k] += (float)(0.001 * (((i * 3 + k) * 7) % 5 - 2) / 2.0);
            poses.pose[i].var[k] = 1e-4f; /* σ 0.01 per sample, 100 samples: 0.001 per mean */
        }
    }
    assert_int_equal(fc_accel_closed_form(&poses, 9.80665f, &start), FC_OK);
    fit = start;
    assert_int_equal(fc_accel_refine(&poses, 9.80665f, &fit), FC_OK);
    assert_true(fit.residual_rms <= start.residual_rms * 1.01f);
    for (k = 0; k < 3; k++) {
        assert_true(fabs(fit.bias[k] - b[k]) < 5.0 * fit.sigma[k]);
        assert_true(fit.sigma[k] > 1e-4f && fit.sigma[k] < 5e-3f);
    }
    assert_true(fit.birge_ratio > 0.0f);
    poses.count = 9;
    assert_int_equal(fc_accel_refine(&poses, 9.80665f, &fit), FC_ERR_TOO_FEW_POSES);
    assert_int_equal(fc_accel_refine(NULL, 9.80665f, &fit), FC_ERR_NULL);
    assert_int_equal(fc_accel_refine(&poses, 0.0f, &fit), FC_ERR_SETTINGS);
}

/* A known hard and soft iron streamed through the moments comes back. */
static void mag_hard_and_soft_iron(void **state)
{
    /* raw = A u + h for unit u; M = A⁻¹ (symmetric A), field 50 */
    const double a[3][3] = {{1.1, 0.05, 0.0}, {0.05, 0.9, 0.02}, {0.0, 0.02, 1.0}};
    const double h[3] = {32768.0 + 120.0, 32768.0 - 80.0, 32768.0 + 15.0};
    fc_moments moments;
    fc_triad_cal_f32 cal;
    int i, j, k;
    (void)state;
    fc_moments_init(&moments);
    for (i = 0; i < 200; i++) {
        /* a spiral over the sphere */
        const double z = -1.0 + (2.0 * i + 1.0) / 200.0, r = sqrt(1.0 - z * z);
        const double u[3] = {r * cos(2.39996 * i), r * sin(2.39996 * i), z};
        float x[3];
        for (j = 0; j < 3; j++) {
            x[j] = (float)(h[j] + 1000.0 * (a[j][0] * u[0] + a[j][1] * u[1] + a[j][2] * u[2]));
        }
        assert_int_equal(fc_moments_add(&moments, x), FC_OK);
    }
    assert_int_equal(fc_mag_fit(&moments, 50.0f, &cal), FC_OK);
    for (j = 0; j < 3; j++) {
        assert_true(fabs(cal.b[j] - h[j]) < 0.05);
        for (k = 0; k < 3; k++) { /* (M A)[j][k] = 50/1000 δ */
            double s = 0.0;
            for (i = 0; i < 3; i++) {
                s += cal.m[j][i] * a[i][k];
            }
            assert_true(fabs(s - (j == k ? 0.05 : 0.0)) < 1e-6);
        }
    }
    assert_int_equal(fc_mag_fit(&moments, -1.0f, &cal), FC_ERR_SETTINGS);
    fc_moments_init(&moments);
    assert_int_equal(fc_mag_fit(&moments, 50.0f, &cal), FC_ERR_TOO_FEW_POSES);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(recovers_a_known_model),
        cmocka_unit_test(offset_binary_counts_work),
        cmocka_unit_test(bad_pose_sets_are_refused),
        cmocka_unit_test(structured_factor_has_the_pattern),
        cmocka_unit_test(refinement_recovers_and_reports_sigma),
        cmocka_unit_test(mag_hard_and_soft_iron),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
