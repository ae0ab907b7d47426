/* The detector finds still poses between moves, gates on the gyro and refuses bad input. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "fieldcal/fieldcal.h"

/* Deterministic noise in [-0.5, 0.5) (a linear congruential generator). */
static double Noise(uint32_t *const seed)
{
    *seed = *seed * 1664525u + 1013904223u;
    return (double)(*seed >> 8) / 16777216.0 - 0.5;
}

/* `poses` holds of 3 s at 100 Hz, separated by 1 s turns of 90° about x, then y; hold
 * `noisy` (-1: none) with 2.5 times the accel noise (a hand-held hold). */
static void Stream(fc_detector *const d, fc_poses *const out, const int poses,
                   const float creep_rad_s, const int noisy)
{
    uint32_t seed = 1u;
    double t = 0.0, angle = 0.0;
    int p, i;
    for (p = 0; p < poses; p++) {
        for (i = 0; i < 400; i++) {
            const int moving = i >= 300;
            const double rate = moving ? 1.5707963 : creep_rad_s;
            const double noise = p == noisy && !moving ? 0.025 : 0.01;
            float a[3], g[3];
            angle += rate * 0.01;
            a[0] = (float)(noise * Noise(&seed));
            a[1] = (float)(9.80665 * sin(angle) + noise * Noise(&seed));
            a[2] = (float)(9.80665 * cos(angle) + noise * Noise(&seed));
            g[0] = (float)(rate + 0.001 * Noise(&seed));
            g[1] = (float)(0.001 * Noise(&seed));
            g[2] = (float)(0.001 * Noise(&seed));
            fc_detect_update(d, t, a, g, out);
            t += 0.01;
        }
    }
    fc_detect_finish(d, out);
}

static void finds_every_hold(void **state)
{
    fc_detector d;
    fc_poses poses = {0};
    fc_detect_cfg cfg = fc_detect_default_cfg;
    (void)state;
    cfg.gyro_rad_s_per_unit = 1.0f;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_OK);
    Stream(&d, &poses, 5, 0.0f, -1);
    assert_int_equal(poses.count, 5);
    /* Each 3 s hold loses half a window at each end to motion plus 0.3 s settling (0.25 s is
     * 2.5 blocks of 0.1 s, taken up as static.nearest_count takes it): 140 samples. */
    assert_true(poses.pose[1].n >= 120 && poses.pose[1].n <= 250);
    assert_true(fabsf(poses.pose[0].mean[2] - 9.80665f) < 0.01f);
}

static void a_noisier_steady_hold_is_a_pose_of_its_own_noise(void **state)
{
    fc_detector d;
    fc_poses poses = {0};
    fc_detect_cfg cfg = fc_detect_default_cfg;
    uint32_t i;
    (void)state;
    cfg.gyro_rad_s_per_unit = 1.0f;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_OK);
    Stream(&d, &poses, 5, 0.0f, 2);
    assert_int_equal(poses.count, 5);
    for (i = 0; i < 5u; i++) {
        assert_int_equal(poses.pose[i].own_noise, i == 2u);
    }
    /* Its own variance: (0.025)² / 12 per axis, 6.25 times the others'. */
    assert_true(poses.pose[2].var[0] > 4.0f * poses.pose[1].var[0]);
    assert_true(poses.pose[2].n >= 120 && poses.pose[2].n <= 250);
}

static void the_gyro_gate_rejects_creep(void **state)
{
    fc_detector d;
    fc_poses poses = {0};
    fc_detect_cfg cfg = fc_detect_default_cfg;
    (void)state;
    cfg.gyro_rad_s_per_unit = 1.0f;
    cfg.noise_reference = 3.0f * 0.01f * 0.01f / 12.0f;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_OK);
    Stream(&d, &poses, 3, 0.0262f, -1); /* 1.5 °/s: the accel alone can call it still */
    assert_int_equal(poses.count, 0);
}

static void bad_settings_and_samples_are_refused(void **state)
{
    fc_detector d;
    fc_poses poses = {0};
    fc_detect_cfg cfg = fc_detect_default_cfg;
    const float nan_sample[3] = {0.0f, NAN, 0.0f};
    (void)state;
    cfg.rate_hz = 0.0f;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_ERR_SETTINGS);
    cfg = fc_detect_default_cfg;
    cfg.blocks_per_window = 100u; /* a window of 101 blocks does not fit the ring */
    assert_int_equal(fc_detect_init(&d, &cfg), FC_ERR_SETTINGS);
    assert_int_equal(fc_detect_init(NULL, &cfg), FC_ERR_NULL);
    cfg = fc_detect_default_cfg;
    cfg.min_pose_s = 3e38f; /* its sample count would overflow */
    assert_int_equal(fc_detect_init(&d, &cfg), FC_ERR_SETTINGS);
    cfg = fc_detect_default_cfg;
    cfg.rate_hz = 9e6;
    cfg.window_s = 1e4f;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_ERR_SETTINGS);
    cfg = fc_detect_default_cfg;
    cfg.gyro_gate_rad_s = INFINITY;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_ERR_SETTINGS);
    cfg = fc_detect_default_cfg;
    assert_int_equal(fc_detect_init(&d, &cfg), FC_OK);
    assert_int_equal(fc_detect_update(&d, 0.0, nan_sample, NULL, &poses), FC_ERR_NONFINITE);
    assert_int_equal(fc_detect_update(&d, INFINITY, nan_sample, NULL, &poses),
                     FC_ERR_NONFINITE);
    assert_int_equal(fc_detect_finish(&d, &poses), FC_OK);
    assert_int_equal(poses.count, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(finds_every_hold),
        cmocka_unit_test(a_noisier_steady_hold_is_a_pose_of_its_own_noise),
        cmocka_unit_test(the_gyro_gate_rejects_creep),
        cmocka_unit_test(bad_settings_and_samples_are_refused),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
