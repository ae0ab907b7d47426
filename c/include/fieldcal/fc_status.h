/**
 * @file fc_status.h
 * @brief Status codes returned by every fallible fieldcal call.
 */
#ifndef FC_STATUS_H
#define FC_STATUS_H

#ifdef __cplusplus
extern "C" {
#endif

/** What a call did; FC_OK is 0, every failure is non-zero. */
typedef enum {
    FC_OK = 0,
    FC_ERR_NULL,          /**< a required pointer was NULL */
    FC_ERR_VERSION,       /**< a calibration struct of another layout version */
    FC_ERR_NONFINITE,     /**< a NaN or inf in an input */
    FC_ERR_SETTINGS,      /**< settings out of range (rate, durations, sizes) */
    FC_ERR_TOO_FEW_POSES, /**< fewer poses than the model needs */
    FC_ERR_DEGENERATE,    /**< the poses lie on a plane or a line, or coincide */
    FC_ERR_NOT_ELLIPSOID, /**< the fitted quadric is not an ellipsoid (not positive definite) */
    FC_ERR_SINGULAR,      /**< the poses cannot determine the model (singular normal matrix) */
    FC_ERR_FULL,          /**< the pose store is full (FC_MAX_POSES): the pose was dropped */
    FC_ERR_NOT_CONVERGED  /**< the refinement stopped before converging */
} fc_status;

/** @brief A short English name of a status, for logs ("ok", "too few poses", ...). */
const char *fc_status_name(fc_status status);

#ifdef __cplusplus
}
#endif

#endif /* FC_STATUS_H */
