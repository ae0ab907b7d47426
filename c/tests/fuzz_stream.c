/**
 * @file fuzz_stream.c
 * @brief A libFuzzer-style target for the sample stream: the bytes are read as samples
 * (t, accel, gyro as float32, t as an increment), fed to the detector and the moments, then
 * coverage, closed form, refinement and the magnetometer fit run on what came out. Every
 * status is allowed; a crash or a sanitizer report is not.
 *
 * With clang: clang -fsanitize=fuzzer,address,undefined. Without it (gcc), build with
 * -DFC_FUZZ_MAIN: main() runs N inputs (argv[1], default 10⁶), each a mutation of a valid
 * stream (poses and turns) or of the previous input, by a fixed-seed xorshift.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fieldcal/fieldcal.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* How far the inputs got: with poses, with a closed form (for the driver's summary). */
static long with_poses, fitted;
static uint32_t last_poses;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static fc_detector d;
    static fc_poses poses;
    static fc_moments moments;
    fc_detect_cfg cfg = fc_detect_default_cfg;
    fc_coverage cov;
    fc_accel_fit_f32 fit;
    fc_triad_cal_f32 mag;
    double t = 0.0;
    size_t i;
    if (size < 1) {
        return 0;
    }
    /* the first byte picks settings: rate, gate on or off, a given reference */
    cfg.rate_hz = 10.0 + (data[0] & 0x3f) * 5.0;
    cfg.gyro_rad_s_per_unit = (data[0] & 0x40) ? 1.0f : 0.0f;
    cfg.noise_reference = (data[0] & 0x80) ? 1e-4f : 0.0f;
    if (fc_detect_init(&d, &cfg) != FC_OK) {
        return 0;
    }
    poses.count = 0u;
    fc_moments_init(&moments);
    for (i = 1; i + 7 * sizeof(float) <= size; i += 7 * sizeof(float)) {
        float v[7];
        memcpy(v, data + i, sizeof v);
        t += (v[0] > 0.0f && v[0] < 1.0f) ? (double)v[0] : 1.0 / cfg.rate_hz;
        (void)fc_detect_update(&d, t, v + 1, (data[0] & 1) ? v + 4 : NULL, &poses);
        (void)fc_moments_add(&moments, v + 1);
    }
    (void)fc_detect_finish(&d, &poses);
    (void)fc_coverage_assess(&poses, &cov);
    with_poses += poses.count > 0u;
    last_poses = poses.count;
    if (fc_accel_closed_form(&poses, 9.80665f, &fit) == FC_OK) {
        fitted++;
        (void)fc_accel_refine(&poses, 9.80665f, &fit);
    }
    (void)fc_mag_fit(&moments, 50.0f, &mag);
    return 0;
}

#ifdef FC_FUZZ_MAIN
static uint64_t state = 88172645463325252ull;

static uint64_t Next(void)
{
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return state;
}

/* A valid stream: the 14 canonical holds of 80 samples at 20 Hz, 10-sample moves between. */
static size_t Seed(uint8_t *buffer, const size_t capacity)
{
    size_t n = 1, p, i;
    buffer[0] = 0x02; /* 20 Hz, no gate, learned reference */
    for (p = 0; p < FC_CANONICAL_COUNT; p++) {
        for (i = 0; i < 90 && n + 28 <= capacity; i++) {
            const int c = (int)(p % FC_CANONICAL_COUNT);
            float v[7] = {0.05f, 0, 0, 0, 0, 0, 0};
            int k;
            for (k = 0; k < 3; k++) {
                const int noise = (int)(Next() % 200u) - 100;
                v[1 + k] = 9.8f * fc_canonical_up[c][k] + 0.01f * (float)noise / 100.0f;
                if (i >= 80) {
                    v[1 + k] += 3.0f * (float)(i - 80);
                }
            }
            memcpy(buffer + n, v, sizeof v);
            n += sizeof v;
        }
    }
    return n;
}

int main(int argc, char **argv)
{
    static uint8_t seed[65536], input[65536];
    const long count = argc > 1 ? atol(argv[1]) : 1000000L;
    const size_t seed_size = Seed(seed, sizeof seed);
    size_t size = seed_size;
    long run;
    double total = 0.0;
    memcpy(input, seed, seed_size);
    LLVMFuzzerTestOneInput(seed, seed_size);
    printf("the seed: %u poses, %s\n", (unsigned)last_poses, fitted ? "fitted" : "not fitted");
    for (run = 0; run < count; run++) {
        const uint64_t r = Next();
        size_t k, flips = 1 + (size_t)(r % 8);
        if (r % 16 == 0) { /* start again from the seed, or a prefix of it */
            size = 1 + (size_t)(Next() % seed_size);
            memcpy(input, seed, size);
        }
        for (k = 0; k < flips; k++) {
            const uint64_t s = Next();
            const size_t at = (size_t)(s % size);
            switch ((s >> 32) % 32) {
            case 0: input[at] ^= (uint8_t)(1u << ((s >> 40) % 8)); break;
            case 1: input[at] = (uint8_t)(s >> 48); break;
            case 3: size = at > 0 ? at : size; break; /* truncate */
            case 2: { /* a special float: NaN, inf, huge, tiny, zero */
                static const uint32_t special[] = {0x7fc00000u, 0x7f800000u, 0xff800000u,
                                                   0x7f7fffffu, 0x00000001u, 0x80000000u};
                const uint32_t f = special[(s >> 40) % 6];
                if (at + 4 <= size) {
                    memcpy(input + at, &f, 4);
                }
                break;
            }
            default: input[at] ^= (uint8_t)(1u << ((s >> 40) % 8)); break;
            }
        }
        LLVMFuzzerTestOneInput(input, size);
        total += (double)size;
        if (run % 16 == 15) { /* small inputs too */
            LLVMFuzzerTestOneInput(input, (size_t)(Next() % 64));
        }
    }
    printf("%ld inputs, mean %.0f bytes (%.0f samples); %ld with poses, %ld fitted\n", count,
           total / (double)count, total / (double)count / 28.0, with_poses, fitted);
    return 0;
}
#endif
