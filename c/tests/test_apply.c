/* Apply: exact float32 maths, the array forms, and every refusal. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "fieldcal/fc_cal.h"

static fc_triad_cal_f32 Example(void)
{
    fc_triad_cal_f32 cal = {FC_CAL_VERSION,
                            {{1.01f, 0.0f, 0.02f}, {-0.01f, 0.99f, 0.03f}, {0.0f, 0.0f, 1.02f}},
                            {0.1f, -0.2f, 0.3f}};
    return cal;
}

static void apply_is_m_times_raw_minus_b(void **state)
{
    const fc_triad_cal_f32 cal = Example();
    const float raw[3] = {1.0f, 2.0f, -3.0f};
    float out[3];
    int i;
    (void)state;
    fc_apply_f32(&cal, raw, out);
    for (i = 0; i < 3; i++) {
        const double want = cal.m[i][0] * (double)(raw[0] - cal.b[0])
                            + cal.m[i][1] * (double)(raw[1] - cal.b[1])
                            + cal.m[i][2] * (double)(raw[2] - cal.b[2]);
        assert_true(fabs(out[i] - want) <= 4 * 1.2e-7 * 4.0);
    }
}

static void arrays_equal_one_sample_at_a_time(void **state)
{
    const fc_triad_cal_f32 cal = Example();
    const float raw[6] = {1.0f, 2.0f, 3.0f, -100.0f, 5.0f, 9.81f};
    const int16_t counts[6] = {1, 2, 3, -32768, 32767, 0};
    float out[6], one[3], fromcounts[6], countsf[6];
    int i;
    (void)state;
    assert_int_equal(fc_apply_array_f32(&cal, raw, out, 2), FC_OK);
    for (i = 0; i < 2; i++) {
        fc_apply_f32(&cal, raw + 3 * i, one);
        assert_memory_equal(one, out + 3 * i, sizeof one);
    }
    assert_int_equal(fc_apply_array_i16(&cal, counts, fromcounts, 2), FC_OK);
    for (i = 0; i < 6; i++) {
        countsf[i] = (float)counts[i];
    }
    assert_int_equal(fc_apply_array_f32(&cal, countsf, out, 2), FC_OK);
    assert_memory_equal(out, fromcounts, sizeof out);
}

static void bad_structs_and_samples_are_refused(void **state)
{
    fc_triad_cal_f32 cal = Example();
    float raw[3] = {1.0f, 2.0f, 3.0f}, out[3];
    const int16_t counts[3] = {0, 0, 0};
    (void)state;
    assert_int_equal(fc_cal_check(NULL), FC_ERR_NULL);
    assert_int_equal(fc_apply_array_f32(&cal, NULL, out, 1), FC_ERR_NULL);
    assert_int_equal(fc_apply_array_f32(&cal, NULL, NULL, 0), FC_OK);
    raw[1] = NAN;
    assert_int_equal(fc_apply_array_f32(&cal, raw, out, 1), FC_ERR_NONFINITE);
    raw[1] = INFINITY;
    assert_int_equal(fc_apply_array_f32(&cal, raw, out, 1), FC_ERR_NONFINITE);
    {
        /* The test reads the first component only: an inf on an axis that M's first row
         * ignores (a zero there) still reaches it, as 0 · inf = NaN. */
        fc_triad_cal_f32 zero = Example();
        float two[6] = {1.0f, 2.0f, 3.0f, 1.0f, 2.0f, 3.0f}, got[6] = {0, 0, 0, 0, 0, 0};
        zero.m[0][0] = zero.m[0][1] = 0.0f;
        two[4] = -INFINITY;
        assert_int_equal(fc_apply_array_f32(&zero, two, got, 2), FC_ERR_NONFINITE);
        assert_true(isfinite(got[0]) && !isfinite(got[3]));
        two[4] = NAN;
        assert_int_equal(fc_apply_array_f32(&zero, two, got, 2), FC_ERR_NONFINITE);
    }
    cal.version = 2u;
    assert_int_equal(fc_cal_check(&cal), FC_ERR_VERSION);
    assert_int_equal(fc_apply_array_i16(&cal, counts, out, 1), FC_ERR_VERSION);
    cal = Example();
    cal.m[2][1] = NAN;
    assert_int_equal(fc_cal_check(&cal), FC_ERR_NONFINITE);
    assert_string_equal(fc_status_name(FC_ERR_VERSION), "calibration struct of another version");
}

static void gsensitivity_is_subtracted(void **state)
{
    const fc_triad_cal_f32 gyro = {FC_CAL_VERSION, {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}, {0, 0, 0}};
    const float g[3][3] = {{0.001f, 0, 0}, {0, 0.002f, 0}, {0, 0, 0.003f}};
    const float raw[3] = {0.1f, 0.2f, 0.3f}, accel[3] = {0.0f, 0.0f, 9.81f};
    float out[3];
    (void)state;
    fc_gyro_apply_gsens_f32(&gyro, g, raw, accel, out);
    assert_true(fabsf(out[2] - (0.3f - 0.003f * 9.81f)) < 1e-7f);
    assert_true(out[0] == 0.1f);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(apply_is_m_times_raw_minus_b),
        cmocka_unit_test(arrays_equal_one_sample_at_a_time),
        cmocka_unit_test(bad_structs_and_samples_are_refused),
        cmocka_unit_test(gsensitivity_is_subtracted),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
