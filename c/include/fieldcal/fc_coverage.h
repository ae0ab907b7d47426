/**
 * @file fc_coverage.h
 * @brief Pose coverage of the full accelerometer model: cond(H), octants, Python's verdict
 * (coverage.assess) and the next orientations to hold (coverage.suggest), so firmware can
 * prompt the user while the poses come in.
 */
#ifndef FC_COVERAGE_H
#define FC_COVERAGE_H

#include <stdint.h>

#include "fc_poses.h"
#include "fc_status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The 6 faces and 8 corners (coverage.CANONICAL), in Python's order. */
#define FC_CANONICAL_COUNT 14
/** Orientations advised at most (coverage.suggest's count). */
#define FC_ADVICE_MAX 4

/** Verdict on a pose set (coverage.Verdict). */
typedef enum {
    FC_VERDICT_GOOD = 0,     /**< cond(H) < 5 and at least 12 poses */
    FC_VERDICT_MARGINAL,     /**< cond(H) from 5 to 20 */
    FC_VERDICT_INSUFFICIENT  /**< fewer than 12 poses, or cond(H) > 20 or unobservable */
} fc_verdict;

/** What coverage.assess says of the poses. All members public. */
typedef struct {
    uint32_t poses;
    float condition_number;   /* cond(H) of the 9-column design; > 1e7 reads as unobservable */
    uint32_t octants;         /* octants holding a direction */
    fc_verdict verdict;
    uint32_t advice_count;    /* 0 when good */
    uint8_t advice[FC_ADVICE_MAX]; /* indices into fc_canonical_names, best first */
    float centre[3];          /* where the directions are taken from, raw units */
} fc_coverage;

/** "+X up", ..., "corner -X-Y-Z up": Python's names of the canonical orientations. */
extern const char *const fc_canonical_names[FC_CANONICAL_COUNT];
/** Unit 'up' directions of the canonical orientations, sensor frame. */
extern const float fc_canonical_up[FC_CANONICAL_COUNT][3];

/**
 * @brief Assess the poses' coverage of the full model (coverage.assess with n_columns = 9 and
 * the centre of coverage.estimate_centre: sphere, then axis-aligned, then Li–Griffiths, each
 * when the previous one's directions observe it). Work space: about 3 KB of stack.
 * @return FC_OK; FC_ERR_NULL; FC_ERR_SETTINGS (count above FC_MAX_POSES); FC_ERR_NONFINITE.
 */
fc_status fc_coverage_assess(const fc_poses *poses, fc_coverage *out);

#ifdef __cplusplus
}
#endif

#endif /* FC_COVERAGE_H */
