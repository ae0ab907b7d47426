/**
 * @file firmware_host.c
 * @brief firmware.c on a simulated board: a device turned through the 6 faces and 8 corners
 * (3 s holds, 1 s turns, 100 Hz) with a known accel error; checks the stored calibration.
 */
#include <math.h>
#include <stdio.h>

#include "firmware.h"

#define RATE_HZ 100.0
#define HOLD 300
#define TURN 100

static long sample;
static int stored;

/* Deterministic noise in [-0.5, 0.5). */
static double Noise(void)
{
    static unsigned long seed = 7ul;
    seed = (seed * 1103515245ul + 12345ul) & 0x7ffffffful;
    return (double)seed / 2147483648.0 - 0.5;
}

/* True accel error: raw = D a + b, D = diag(1.02, 0.98, 1.01) C, α = 0.01, β = −0.02, γ = 0. */
static void Raw(const double a[3], float raw[3])
{
    raw[0] = (float)(1.02 * (a[0] + 0.01 * a[2]) + 0.2 + 0.005 * Noise());
    raw[1] = (float)(0.98 * (-0.02 * a[0] + a[1]) - 0.1 + 0.005 * Noise());
    raw[2] = (float)(1.01 * a[2] + 0.3 + 0.005 * Noise());
}

int board_read_imu(double *const t_s, float accel[3], float gyro[3])
{
    const long pose = sample / (HOLD + TURN), within = sample % (HOLD + TURN);
    double up[3], a[3];
    int k;
    if (pose >= FC_CANONICAL_COUNT) {
        return 0;
    }
    for (k = 0; k < 3; k++) {
        up[k] = fc_canonical_up[pose][k];
    }
    gyro[0] = gyro[1] = gyro[2] = 0.0f;
    if (within >= HOLD && pose + 1 < FC_CANONICAL_COUNT) {
        /* turning at a steady rate on the great circle to the next pose (about any axis
         * across an antipodal pair), the gyro reading the rate about a × p */
        const double s = (double)(within - HOLD) / TURN;
        double p[3], dot = 0.0, norm = 0.0, angle;
        for (k = 0; k < 3; k++) {
            dot += up[k] * fc_canonical_up[pose + 1][k];
        }
        for (k = 0; k < 3; k++) {
            p[k] = fc_canonical_up[pose + 1][k] - dot * up[k];
            norm += p[k] * p[k];
        }
        if (norm < 1e-12) { /* antipodal: turn about the next axis over */
            p[0] = up[1];
            p[1] = up[2];
            p[2] = up[0];
            norm = 1.0;
        }
        angle = atan2(sqrt(norm), dot);
        for (k = 0; k < 3; k++) {
            const double u = up[k];
            p[k] /= sqrt(norm);
            up[k] = cos(angle * s) * u + sin(angle * s) * p[k];
        }
        gyro[0] = (float)(angle * RATE_HZ / TURN * (up[1] * p[2] - up[2] * p[1]));
        gyro[1] = (float)(angle * RATE_HZ / TURN * (up[2] * p[0] - up[0] * p[2]));
        gyro[2] = (float)(angle * RATE_HZ / TURN * (up[0] * p[1] - up[1] * p[0]));
    }
    for (k = 0; k < 3; k++) {
        a[k] = 9.80665 * up[k];
    }
    Raw(a, accel);
    *t_s = (double)sample / RATE_HZ;
    sample++;
    return 1;
}

void board_prompt(const char *const message, const char *const detail)
{
    printf("%s%s%s\n", message, detail ? " " : "", detail ? detail : "");
}

void board_store(const fc_triad_cal_f32 *const cal)
{
    (void)cal;
    stored = 1;
}

int main(void)
{
    fc_triad_cal_f32 cal;
    const double a[3] = {0.0, 0.0, 9.80665};
    float raw[3], out[3];
    const fc_status status = firmware_calibrate(RATE_HZ, 1.0f, &cal);
    if (status != FC_OK || !stored) {
        printf("failed: %s\n", fc_status_name(status));
        return 1;
    }
    Raw(a, raw);
    firmware_apply(&cal, raw, out);
    printf("calibrated +Z up: %.4f %.4f %.4f m/s^2\n", out[0], out[1], out[2]);
    /* the noise (0.005 raw) sets the accuracy */
    return fabs(out[2] - 9.80665) < 0.01 && fabs(out[0]) < 0.02 && fabs(out[1]) < 0.02 ? 0 : 1;
}
