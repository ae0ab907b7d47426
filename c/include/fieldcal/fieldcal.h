/**
 * @file fieldcal.h
 * @brief fieldcal-c: apply and fit sensor calibrations on the device. Include this one header.
 */
#ifndef FIELDCAL_H
#define FIELDCAL_H

#include "fc_config.h"
#include "fc_status.h"
#include "fc_cal.h"
#include "fc_poses.h"
#include "fc_detect.h"
#include "fc_ellipsoid.h"
#include "fc_accel.h"
#if FC_WITH_COVERAGE
#include "fc_coverage.h"
#endif
#if FC_WITH_MAG
#include "fc_mag.h"
#endif

#endif /* FIELDCAL_H */
