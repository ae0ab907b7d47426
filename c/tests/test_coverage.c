/* Coverage: faces and corners are good, the six faces alone cannot observe the angles, and the
 * advice for them is the corners. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "fieldcal/fieldcal.h"

static void Canonical(fc_poses *const poses, const int count, const float offset)
{
    int i, k;
    poses->count = (uint32_t)count;
    for (i = 0; i < count; i++) {
        for (k = 0; k < 3; k++) {
            poses->pose[i].mean[k] = offset + 2048.0f * fc_canonical_up[i][k];
        }
        poses->pose[i].n = 100;
    }
}

static void faces_and_corners_are_good(void **state)
{
    fc_poses poses;
    fc_coverage cov;
    (void)state;
    Canonical(&poses, 14, 32768.0f); /* offset-binary counts: judged about the centre */
    assert_int_equal(fc_coverage_assess(&poses, &cov), FC_OK);
    assert_int_equal(cov.verdict, FC_VERDICT_GOOD);
    assert_int_equal(cov.octants, 8);
    assert_int_equal(cov.advice_count, 0);
    assert_true(cov.condition_number < 2.0f);
    assert_true(fabsf(cov.centre[0] - 32768.0f) < 0.01f);
}

static void six_faces_ask_for_corners(void **state)
{
    fc_poses poses;
    fc_coverage cov;
    unsigned i;
    (void)state;
    Canonical(&poses, 6, 0.0f);
    assert_int_equal(fc_coverage_assess(&poses, &cov), FC_OK);
    assert_int_equal(cov.verdict, FC_VERDICT_INSUFFICIENT);
    assert_true(isinf(cov.condition_number));
    assert_int_equal(cov.advice_count, FC_ADVICE_MAX);
    for (i = 0; i < cov.advice_count; i++) {
        assert_true(cov.advice[i] >= 6); /* corners */
    }
}

static void bad_input_is_refused(void **state)
{
    fc_poses poses;
    fc_coverage cov;
    (void)state;
    Canonical(&poses, 14, 0.0f);
    assert_int_equal(fc_coverage_assess(NULL, &cov), FC_ERR_NULL);
    poses.pose[2].mean[0] = NAN;
    assert_int_equal(fc_coverage_assess(&poses, &cov), FC_ERR_NONFINITE);
    poses.count = FC_MAX_POSES + 1u;
    assert_int_equal(fc_coverage_assess(&poses, &cov), FC_ERR_SETTINGS);
    poses.count = 0;
    assert_int_equal(fc_coverage_assess(&poses, &cov), FC_OK);
    assert_int_equal(cov.verdict, FC_VERDICT_INSUFFICIENT);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(faces_and_corners_are_good),
        cmocka_unit_test(six_faces_ask_for_corners),
        cmocka_unit_test(bad_input_is_refused),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
