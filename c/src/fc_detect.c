/**
 * @file fc_detect.c
 * @brief Streaming static-pose detector (see fc_detect.h).
 */
#include <math.h>
#include <string.h>

#include "fieldcal/fc_detect.h"
#include "fc_linalg.h"

/* Upper 1e-5 quantile of the standard normal (stats.normal_quantile(1e-5)). */
#define FALSE_ALARM_Z 4.264890793922825
/* Step of the median tracking of the learned reference: a factor 1 ± 1/32 per still window. */
#define TRACK_STEP (1.0 / 32.0)

const fc_detect_cfg fc_detect_default_cfg = {
    100.0f, 1.0f, 0.25f, 1.0f, 10u, 0.0f, 0.0f, 0.0f, 0.0f, 0.00872664626f,
};

/* Python's round(): halves to even, so block counts equal static.py's. */
static uint32_t RoundEven(const double x)
{
    const double f = floor(x);
    const double r = x - f;
    uint32_t i = (uint32_t)f;
    if (r > 0.5 || (r == 0.5 && (i % 2u) == 1u)) {
        i++;
    }
    return i;
}

static int Finite(const double x)
{
    return x - x == 0.0;
}

fc_status fc_detect_init(fc_detector *const d, const fc_detect_cfg *const cfg)
{
    double window_samples, dof, a;
    if (d == NULL || cfg == NULL) {
        return FC_ERR_NULL;
    }
    /* The ranges of static.DetectorSettings; beyond them the sample counts overflow 32 bits. */
    if (!(cfg->rate_hz > 0.0 && cfg->rate_hz < 1e7) || !(cfg->window_s >= 1e-3f)
        || !(cfg->window_s <= 1e4f) || !(cfg->min_pose_s >= 1e-3f) || !(cfg->min_pose_s <= 1e5f)
        || !(cfg->settle_s >= 0.0f) || !(cfg->settle_s <= 1e4f)
        || !(cfg->window_s * cfg->rate_hz <= 1e9) || !(cfg->min_pose_s * cfg->rate_hz <= 1e9)
        || cfg->blocks_per_window == 0u || !(cfg->threshold_ratio >= 0.0f)
        || !(cfg->threshold_ratio < 1e30f) || !(cfg->noise_reference >= 0.0f)
        || !(cfg->noise_reference < 1e30f) || !(cfg->noise_floor >= 0.0f)
        || !(cfg->noise_floor < 1e30f) || !(cfg->gyro_rad_s_per_unit >= 0.0f)
        || !(cfg->gyro_rad_s_per_unit < 1e30f) || !(cfg->gyro_gate_rad_s > 0.0f)
        || !(cfg->gyro_gate_rad_s < 1e30f)) {
        return FC_ERR_SETTINGS;
    }
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    window_samples = (double)cfg->window_s * cfg->rate_hz;
    d->length = RoundEven(window_samples / cfg->blocks_per_window);
    if (d->length < 1u) {
        d->length = 1u;
    }
    d->half = RoundEven(window_samples / d->length) / 2u;
    if (d->half < 1u) {
        d->half = 1u;
    }
    d->settle = RoundEven((double)cfg->settle_s * cfg->rate_hz / d->length);
    if (2u * d->half + 1u > FC_DETECT_RING || d->half + d->settle + 1u > FC_DETECT_RING) {
        return FC_ERR_SETTINGS;
    }
    d->min_samples = (uint32_t)ceil((double)cfg->min_pose_s * cfg->rate_hz);
    d->full_samples = (uint32_t)ceil(0.9 * (2u * d->half + 1u) * d->length);
    if (cfg->threshold_ratio > 0.0f) {
        d->ratio = cfg->threshold_ratio;
    } else {
        dof = (double)(2u * d->half + 1u) * d->length - 1.0;
        if (dof < 2.0) {
            dof = 2.0;
        }
        a = 1.0 - 2.0 / (9.0 * dof) + FALSE_ALARM_Z * sqrt(2.0 / (9.0 * dof));
        d->ratio = (float)(a * a * a);
    }
    if (cfg->noise_reference > 0.0f) {
        d->reference = cfg->noise_reference > cfg->noise_floor ? cfg->noise_reference
                                                               : cfg->noise_floor;
        d->learned = 1;
    }
    return FC_OK;
}

static const fc_block *Block(const fc_detector *const d, const uint32_t j)
{
    return &d->ring[j % FC_DETECT_RING];
}

/* Close the current run at block `last` (exclusive): a pose when long enough, merged with the
 * previous one when it continues it. */
static fc_status CloseRun(fc_detector *const d, const uint32_t last, fc_poses *const poses)
{
    double mean[3], var[3];
    int k;
    fc_pose_f32 *prev;
    d->in_run = 0;
    if (d->pn < d->min_samples || d->pn < 2u) {
        return FC_OK;
    }
    for (k = 0; k < 3; k++) {
        const double m = d->ps[k] / d->pn;
        const double m2 = d->pss[k] - d->ps[k] * m;
        mean[k] = m + d->ref[k];
        var[k] = (m2 > 0.0 ? m2 : 0.0) / (d->pn - 1u);
    }
    prev = (poses->count > 0u) ? &poses->pose[poses->count - 1u] : NULL;
    if (d->have_last && prev != NULL
        && d->run_first + d->settle - d->last_pose_end <= 3u * (2u * d->half + 1u)) {
        int same = 1;
        for (k = 0; k < 3; k++) {
            const double se = sqrt((double)prev->var[k] / prev->n + var[k] / d->pn);
            if (!(fabs((double)prev->mean[k] - mean[k]) <= 5.0 * se)) {
                same = 0;
            }
        }
        if (same) {
            /* Continue the previous pose: pooled mean and scatter. */
            const double n = (double)prev->n + d->pn;
            for (k = 0; k < 3; k++) {
                const double delta = mean[k] - prev->mean[k];
                const double m2 = (double)prev->var[k] * (prev->n - 1u)
                                  + var[k] * (d->pn - 1u) + delta * delta * prev->n * d->pn / n;
                prev->mean[k] = fc_la_to_float(prev->mean[k] + delta * d->pn / n);
                prev->var[k] = fc_la_to_float(m2 / (n - 1.0));
            }
            prev->n += d->pn;
            prev->t_end_s = fc_la_to_float(d->pt1);
            d->last_pose_end = last - d->settle;
            return FC_OK;
        }
    }
    if (poses->count >= FC_MAX_POSES) {
        d->rejected_full++;
        return FC_ERR_FULL;
    }
    prev = &poses->pose[poses->count++];
    for (k = 0; k < 3; k++) {
        prev->mean[k] = fc_la_to_float(mean[k]);
        prev->var[k] = fc_la_to_float(var[k]);
    }
    prev->n = d->pn;
    prev->t_start_s = fc_la_to_float(d->pt0);
    prev->t_end_s = fc_la_to_float(d->pt1);
    d->have_last = 1;
    d->last_pose_end = last - d->settle;
    return FC_OK;
}

/* Judge block c with the blocks up to `newest` in the ring. */
static fc_status Judge(fc_detector *const d, const uint32_t c, const uint32_t newest,
                       fc_poses *const poses)
{
    const uint32_t lo = c >= d->half ? c - d->half : 0u;
    const uint32_t hi = c + d->half < newest ? c + d->half : newest;
    double n = 0.0, wm[3] = {0, 0, 0}, m2[3] = {0, 0, 0}, g[3] = {0, 0, 0}, trace = 0.0;
    int still = 0, k;
    uint32_t j;
    for (j = lo; j <= hi; j++) {
        const fc_block *const b = Block(d, j);
        n += b->n;
        for (k = 0; k < 3; k++) {
            wm[k] += (double)b->n * b->mean[k];
            g[k] += (double)b->n * b->gyro[k];
        }
    }
    for (k = 0; k < 3; k++) {
        wm[k] /= n;
        g[k] /= n;
    }
    for (j = lo; j <= hi; j++) {
        const fc_block *const b = Block(d, j);
        for (k = 0; k < 3; k++) {
            const double dm = b->mean[k] - wm[k];
            m2[k] += b->m2[k] + b->n * dm * dm;
        }
    }
    for (k = 0; k < 3; k++) {
        trace += m2[k] / (n > 1.0 ? n - 1.0 : 1.0);
    }
    if (n >= d->full_samples) {
        if (!d->learned) {
            d->reference = trace > d->cfg.noise_floor ? trace : d->cfg.noise_floor;
            d->learned = 1;
        }
        still = trace < d->ratio * d->reference;
    }
    if (still && d->cfg.gyro_rad_s_per_unit > 0.0f) {
        double up[3], norm = 0.0, w[3], along = 0.0, perp = 0.0;
        if (d->gyro_level_n == 0.0) {
            for (k = 0; k < 3; k++) {
                d->gyro_level[k] = g[k];
            }
        }
        for (k = 0; k < 3; k++) {
            up[k] = wm[k] + d->ref[k];
            norm += up[k] * up[k];
            w[k] = (g[k] - d->gyro_level[k]) * d->cfg.gyro_rad_s_per_unit;
        }
        norm = sqrt(norm);
        for (k = 0; k < 3; k++) {
            up[k] = norm > 0.0 ? up[k] / norm : 0.0;
            along += w[k] * up[k];
        }
        for (k = 0; k < 3; k++) {
            const double r = w[k] - along * up[k];
            perp += r * r;
        }
        still = sqrt(perp) <= d->cfg.gyro_gate_rad_s;
        /* The still level: a running mean over the windows whose whole rate is under the
         * gate, so that turning about gravity (let through above) does not pull it. */
        if (still && sqrt(perp + along * along) <= d->cfg.gyro_gate_rad_s) {
            d->gyro_level_n += 1.0;
            for (k = 0; k < 3; k++) {
                d->gyro_level[k] += (g[k] - d->gyro_level[k]) / d->gyro_level_n;
            }
        }
    }
    if (still && d->cfg.noise_reference == 0.0f) {
        /* Track the median of the still windows, as static._noise_reference takes it. */
        d->reference *= trace > d->reference ? 1.0 + TRACK_STEP : 1.0 - TRACK_STEP;
        if (d->reference < d->cfg.noise_floor) {
            d->reference = d->cfg.noise_floor;
        }
    }
    if (!still) {
        return d->in_run ? CloseRun(d, c, poses) : FC_OK;
    }
    if (!d->in_run) {
        d->in_run = 1;
        d->run_first = c;
        d->pn = 0u;
        for (k = 0; k < 3; k++) {
            d->ps[k] = 0.0;
            d->pss[k] = 0.0;
        }
    }
    /* Block c − settle is inside the trimmed run [first + settle, last − settle) once c is
     * still and at least 2·settle blocks into the run. */
    if (c >= d->run_first + 2u * d->settle) {
        const fc_block *const b = Block(d, c - d->settle);
        if (d->pn == 0u) {
            d->pt0 = b->t_first;
        }
        d->pt1 = b->t_last;
        for (k = 0; k < 3; k++) {
            d->ps[k] += (double)b->n * b->mean[k];
            d->pss[k] += (double)b->n * b->mean[k] * b->mean[k] + b->m2[k];
        }
        d->pn += b->n;
    }
    return FC_OK;
}

static fc_status CompleteBlock(fc_detector *const d, fc_poses *const poses)
{
    fc_block *const b = &d->ring[d->blocks % FC_DETECT_RING];
    int k;
    for (k = 0; k < 3; k++) {
        const double m = d->bs[k] / d->bn;
        const double m2 = d->bss[k] - d->bs[k] * m;
        b->mean[k] = fc_la_to_float(m);
        b->m2[k] = fc_la_to_float(m2 > 0.0 ? m2 : 0.0);
        b->gyro[k] = fc_la_to_float(d->bg[k] / d->bn);
        d->bs[k] = d->bss[k] = d->bg[k] = 0.0;
    }
    b->n = d->bn;
    b->t_first = d->bt0;
    b->t_last = d->bt1;
    d->bn = 0u;
    d->blocks++;
    if (d->blocks > d->half) {
        const uint32_t c = d->blocks - 1u - d->half;
        d->decided = c + 1u;
        return Judge(d, c, d->blocks - 1u, poses);
    }
    return FC_OK;
}

fc_status fc_detect_update(fc_detector *const d, const double t_s, const float accel[3],
                           const float gyro[3], fc_poses *const poses)
{
    int k;
    if (d == NULL || accel == NULL || poses == NULL) {
        return FC_ERR_NULL;
    }
    if (!Finite(t_s) || !Finite(accel[0]) || !Finite(accel[1]) || !Finite(accel[2])
        || (gyro != NULL && (!Finite(gyro[0]) || !Finite(gyro[1]) || !Finite(gyro[2])))) {
        return FC_ERR_NONFINITE;
    }
    if (!d->started) {
        for (k = 0; k < 3; k++) {
            d->ref[k] = accel[k];
        }
        d->started = 1;
    }
    if (d->bn == 0u) {
        d->bt0 = t_s;
    }
    for (k = 0; k < 3; k++) {
        const double x = (double)accel[k] - d->ref[k];
        d->bs[k] += x;
        d->bss[k] += x * x;
        /* Without a gyro reading the sample is taken at the still level: no rotation seen. */
        d->bg[k] += gyro != NULL ? (double)gyro[k] : d->gyro_level[k];
    }
    d->bt1 = t_s;
    d->bn++;
    return d->bn == d->length ? CompleteBlock(d, poses) : FC_OK;
}

fc_status fc_detect_finish(fc_detector *const d, fc_poses *const poses)
{
    fc_status status = FC_OK, s;
    if (d == NULL || poses == NULL) {
        return FC_ERR_NULL;
    }
    if (d->bn > 0u) {
        status = CompleteBlock(d, poses);
    }
    while (d->decided < d->blocks) {
        s = Judge(d, d->decided, d->blocks - 1u, poses);
        d->decided++;
        if (s != FC_OK) {
            status = s;
        }
    }
    if (d->in_run) {
        s = CloseRun(d, d->blocks, poses);
        if (s != FC_OK) {
            status = s;
        }
    }
    return status;
}

float fc_detect_reference(const fc_detector *const d)
{
    return d == NULL ? 0.0f : fc_la_to_float(d->reference);
}
