/**
 * @file firmware.h
 * @brief The board functions firmware.c calls, and its two entry points.
 */
#ifndef FIRMWARE_H
#define FIRMWARE_H

#include "fieldcal/fieldcal.h"

/** Next IMU sample: time (s), accel and gyro in raw units; 0 when the stream ends. */
int board_read_imu(double *t_s, float accel[3], float gyro[3]);
/** Show a prompt to the user; detail may be NULL. */
void board_prompt(const char *message, const char *detail);
/** Keep the calibration (flash, EEPROM). */
void board_store(const fc_triad_cal_f32 *cal);

/**
 * @brief Detect poses while the user turns the device, prompting the next orientation until
 * the coverage is good, then fit and store.
 * @return FC_OK, or why the calibration was refused.
 */
fc_status firmware_calibrate(double rate_hz, float gyro_rad_s_per_unit, fc_triad_cal_f32 *cal);

/** @brief Calibrated accel, m/s². */
void firmware_apply(const fc_triad_cal_f32 *cal, const float raw[3], float out_m_s2[3]);

#endif /* FIRMWARE_H */
