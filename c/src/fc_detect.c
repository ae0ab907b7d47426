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
#if FC_WITH_NOISY_HOLDS
/* Upper 1e-5 / 2^j quantiles of the standard normal, j = 0..10 (stats.normal_quantile): the
 * Bonferroni-corrected bounds of the steadiness test over up to 1024 segments. */
static const double BonferroniZTable[11] = {
    4.264891, 4.417173, 4.564788, 4.708130, 4.847543, 4.983328,
    5.115748, 5.245038, 5.371406, 5.495039, 5.616103,
};
/* A hold noisier than the still noise is still a hold while its window variance stays under
 * this many times the threshold (static.NOISY_WINDOW_RATIO). */
#define NOISY_WINDOW_RATIO 16.0
#endif
/* Step of the median tracking of the learned reference: a factor 1 ± 1/32 per still window. */
#define TRACK_STEP (1.0 / 32.0)

const fc_detect_cfg fc_detect_default_cfg = {
    100.0f, 1.0f, 0.25f, 1.0f, 10u, 0.0f, 0.0f, 0.0f, 0.0f, 0.00872664626f,
};

/* static.RATE_NOISE: the relative error of a rate estimated from time stamps. */
#define RATE_NOISE 1e-9

/* |x − y| ≤ RATE_NOISE · max(1, x), for x ≥ 0 (no libm fabs). */
static int Near(const double x, const double y)
{
    const double d = x > y ? x - y : y - x;
    return d <= RATE_NOISE * (x > 1.0 ? x : 1.0);
}

/* static.nearest_count of a count x ≥ 0: the nearest whole number, a count within
 * RATE_NOISE of a half taken up (0.25 s of 0.1 s blocks is 3 at 100 Hz exactly, as at
 * 99.99999999 or 100.0000001 Hz), so the block counts equal static.py's. Beyond 1e9
 * (settings the ring rejects anyway) 1e9, so that the conversion is defined; the truncation
 * of a non-negative x is its floor (no libm floor: 264 B on the M4F). */
static uint32_t NearestCount(double x)
{
    uint32_t i, twice;
    x = x < 1e9 ? x : 1e9;
    twice = (uint32_t)(2.0 * x + 0.5);
    if (Near(2.0 * x, twice)) {
        return (twice + 1u) / 2u;
    }
    i = (uint32_t)x;
    return x - i > 0.5 ? i + 1u : i;
}

/* The least count ≥ x, for 0 ≤ x < 2^32 (no libm ceil: 256 B on the M4F). */
static uint32_t CeilCount(const double x)
{
    const uint32_t i = (uint32_t)x;
    return i < x ? i + 1u : i;
}

/* static.least_count of a count x from the rate: a count within RATE_NOISE of a whole
 * number is that number, any other its ceiling. */
static uint32_t LeastCount(const double x)
{
    const uint32_t i = NearestCount(x);
    return Near(x, i) ? i : CeilCount(x);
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
    d->noise_floor = cfg->noise_floor;
    d->gyro_scale = cfg->gyro_rad_s_per_unit;
    d->gyro_gate = cfg->gyro_gate_rad_s;
    d->track = cfg->noise_reference == 0.0f;
    window_samples = (double)cfg->window_s * cfg->rate_hz;
    d->length = NearestCount(window_samples / cfg->blocks_per_window);
    if (d->length < 1u) {
        d->length = 1u;
    }
    d->half = NearestCount(window_samples / d->length) / 2u;
    if (d->half < 1u) {
        d->half = 1u;
    }
    d->settle = NearestCount((double)cfg->settle_s * cfg->rate_hz / d->length);
    if (2u * d->half + 1u > FC_DETECT_RING || d->half + d->settle + 1u > FC_DETECT_RING) {
        return FC_ERR_SETTINGS;
    }
    d->tail = UINT32_MAX;
    d->min_samples = LeastCount((double)cfg->min_pose_s * cfg->rate_hz);
    d->full_samples = CeilCount(0.9 * (2u * d->half + 1u) * d->length);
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

/* Block j, one of the FC_DETECT_RING newest (the ring's slot by a subtraction, not a
 * division). */
static const fc_block *Block(const fc_detector *const d, const uint32_t j)
{
    const uint32_t back = d->blocks - j; /* 1 for the newest */
    return &d->ring[d->slot >= back ? d->slot - back : d->slot + FC_DETECT_RING - back];
}

/* Block j's sample count. */
static uint32_t BlockN(const fc_detector *const d, const uint32_t j)
{
    return j == d->tail ? d->tail_n : d->length;
}

/* Add block b of n samples to a pose's batches: per batch size, a batch closes when the block
 * count is a multiple of it (one division for each that does). Python takes count // 20
 * blocks a batch (at most FC_BATCHES here) with count the pose's final one, so sizes under
 * the count so far // 20 can no longer be the pose's and are not kept up. */
static void AddBatches(fc_batches *const a, const fc_block *const b, const uint32_t count)
{
    const float n = (float)count;
    uint32_t j;
    int k;
    if (a->blocks == 0u) {
        for (k = 0; k < 3; k++) {
            a->shift[k] = b->mean[k];
        }
    }
    for (k = 0; k < 3; k++) {
        a->sum[k] += n * (b->mean[k] - a->shift[k]);
    }
    a->n += count;
    a->blocks++;
    j = a->blocks / 20u;
    j = j < 2u ? 0u : (j > FC_BATCHES ? FC_BATCHES - 1u : j - 1u);
    for (; j < FC_BATCHES; j++) {
        if (a->blocks % (j + 1u) == 0u) {
            const float inverse = 1.0f / (float)(a->n - a->n_at[j]);
            for (k = 0; k < 3; k++) {
                const float batch = a->sum[k] - a->at[j][k];
                a->s2[j][k] += batch * batch * inverse;
                a->at[j][k] = a->sum[k];
            }
            a->n_at[j] = a->n;
        }
    }
}

/* The per-sample variance the batch means imply (static.pose_from_blocks: count // 20 blocks
 * a batch, the remainder left out) and its degrees of freedom; with fewer than 3 batches, var
 * (the sample variance) is kept and its dof is n − 1. */
static uint16_t BatchVariance(const fc_batches *const a, const uint32_t n, double var[3])
{
    uint32_t per = a->blocks / 20u, batches;
    int k;
    per = per < 1u ? 1u : (per > FC_BATCHES ? FC_BATCHES : per);
    batches = a->blocks / per;
    if (batches < 3u) {
        return (uint16_t)(n - 1u < 65535u ? n - 1u : 65535u);
    }
    for (k = 0; k < 3; k++) {
        const double s1 = a->at[per - 1u][k], w = a->n_at[per - 1u];
        const double m2 = a->s2[per - 1u][k] - s1 * s1 / w;
        var[k] = (m2 > 0.0 ? m2 : 0.0) / (batches - 1u);
    }
    return (uint16_t)(batches - 1u < 65535u ? batches - 1u : 65535u);
}

/* Close the current run at block `last` (exclusive): a pose when long enough, merged with the
 * previous one when it continues it. */
static fc_status CloseRun(fc_detector *const d, const uint32_t last, fc_poses *const poses)
{
    double mean[3], var[3];
    int k;
    uint16_t dof;
    fc_pose_f32 *prev;
    d->in_run = 0;
    if (d->pn < d->min_samples || d->pn < 2u) {
        return FC_OK;
    }
#if FC_WITH_NOISY_HOLDS
    d->covered += d->pn; /* an ordinary pose inside the near-still run (static._noisier_holds) */
#endif
    for (k = 0; k < 3; k++) {
        const double m = d->ps[k] / d->pn;
        const double m2 = d->pss[k] - d->ps[k] * m;
        mean[k] = m + d->ref[k];
        var[k] = (m2 > 0.0 ? m2 : 0.0) / (d->pn - 1u);
    }
    dof = BatchVariance(&d->run_batches, d->pn, var);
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
            /* Continue the previous pose: pooled mean, and the variances pooled by their
             * degrees of freedom (Python regroups the blocks of both into ≈ 20 batches). */
            const double n = (double)prev->n + d->pn, dofs = (double)prev->dof + dof;
            for (k = 0; k < 3; k++) {
                const double delta = mean[k] - prev->mean[k];
                prev->mean[k] = fc_la_to_float(prev->mean[k] + delta * d->pn / n);
                prev->var[k] = fc_la_to_float(((double)prev->var[k] * prev->dof + var[k] * dof)
                                              / (dofs > 0.0 ? dofs : 1.0));
            }
            prev->dof = (uint16_t)(dofs < 65535.0 ? dofs : 65535.0);
            prev->n += d->pn;
            prev->t_end_s = d->pt1;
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
    prev->own_noise = 0u;
    prev->dof = dof;
    prev->t_start_s = d->pt0;
    prev->t_end_s = d->pt1;
    d->have_last = 1;
    d->last_pose_end = last - d->settle;
    return FC_OK;
}

#if FC_WITH_NOISY_HOLDS
/* The upper p-quantile of χ²(dof)/dof for the normal quantile z (Wilson–Hilferty,
 * stats.chi2_ratio_quantile). */
static double ChiRatio(const double dof, const double z)
{
    const double a = 1.0 - 2.0 / (9.0 * dof) + z * sqrt(2.0 / (9.0 * dof));
    return a * a * a;
}

/* The normal quantile at 1e-5 / parts, interpolated within the octave of parts. */
static double BonferroniZ(const uint32_t parts)
{
    uint32_t j = 0u, low = 1u;
    while (j < 10u && 2u * low <= parts) {
        low *= 2u;
        j++;
    }
    if (j == 10u) {
        return BonferroniZTable[10];
    }
    return BonferroniZTable[j]
           + (BonferroniZTable[j + 1u] - BonferroniZTable[j]) * (double)(parts - low) / low;
}

/* Commit a complete segment (sums s, ss about ref over n samples) to the steadiness tests. */
static void CommitSegment(fc_detector *const d, const double s[3], const double ss[3],
                          const uint32_t n)
{
    double trace = 0.0, dof = n > 3u ? n - 1.0 : 2.0;
    int k;
    d->segments++;
    for (k = 0; k < 3; k++) {
        const double m2 = ss[k] - s[k] * (s[k] / n);
        trace += (m2 > 0.0 ? m2 : 0.0) / (n > 1u ? n - 1.0 : 1.0);
    }
    d->seg_dof_trace += dof * trace;
    d->seg_dof += dof;
    if (d->segments == 1u || trace < d->seg_min) {
        d->seg_min = trace;
    }
    if (d->segments == 1u || trace > d->seg_max) {
        d->seg_max = trace;
    }
}

/* Add block b of n samples (sums s, ss; inside the trimmed near-still run) to its sums and
 * its filling segment. */
static void NearAdd(fc_detector *const d, const fc_block *const b, const uint32_t n,
                    const double s[3], const double ss[3])
{
    int k;
    if (d->nn == 0u) {
        d->nt0 = b->t_first;
    }
    d->nt1 = b->t_last;
    for (k = 0; k < 3; k++) {
        d->ns[k] += s[k];
        d->nss[k] += ss[k];
        d->gs[k] += s[k];
        d->gss[k] += ss[k];
    }
    d->nn += n;
    d->gn += n;
    AddBatches(&d->near_batches, b, n);
    if (++d->gblocks == 2u * d->half + 1u) {
        if (d->hn > 0u) {
            CommitSegment(d, d->hs, d->hss, d->hn);
        }
        for (k = 0; k < 3; k++) {
            d->hs[k] = d->gs[k];
            d->hss[k] = d->gss[k];
            d->gs[k] = d->gss[k] = 0.0;
        }
        d->hn = d->gn;
        d->gn = d->gblocks = 0u;
    }
}

/* static._unsteady, with trace the run's variance trace and batch_trace that of its batch
 * means (batch_dof degrees of freedom): steady when the batch means scatter no more than
 * white noise would, and no segment's trace lies outside the χ² ratio quantiles against the
 * pooled one. */
static int Steady(fc_detector *const d, const double trace, const double batch_trace,
                  const uint32_t batch_dof)
{
    double dof, pooled, z, low;
    int k;
    if (d->gn > 0u) { /* a remainder shorter than a window joins the last segment */
        for (k = 0; k < 3; k++) {
            d->hs[k] += d->gs[k];
            d->hss[k] += d->gss[k];
        }
        d->hn += d->gn;
    }
    if (d->hn > 0u) {
        CommitSegment(d, d->hs, d->hss, d->hn);
    }
    /* Not wandering: the batch means' scatter as a per-sample variance against the sample
     * variance, under the χ²(batches − 1) ratio quantile (static._unsteady). */
    if (batch_trace / (trace > 1e-300 ? trace : 1e-300)
        > ChiRatio(batch_dof > 2u ? batch_dof : 2.0, FALSE_ALARM_Z)) {
        return 0;
    }
    dof = d->seg_dof / d->segments;
    pooled = d->seg_dof_trace / d->seg_dof;
    pooled = pooled > 1e-300 ? pooled : 1e-300;
    z = BonferroniZ(d->segments > 2u ? d->segments : 2u);
    low = ChiRatio(dof, -z);
    return d->seg_max / pooled <= ChiRatio(dof, z) && d->seg_min / pooled >= (low > 0.0 ? low : 0.0);
}

/* Close the near-still run: a noisier hold when long enough, mostly not an ordinary pose,
 * louder than the threshold and steady; it replaces the ordinary poses found inside it. */
static fc_status CloseNear(fc_detector *const d, fc_poses *const poses)
{
    double var[3], own[3], trace = 0.0;
    fc_pose_f32 *p;
    uint16_t dof;
    int k;
    d->in_near = 0;
    if (d->nn < d->min_samples || d->nn < 2u || !(2.0 * d->covered < d->nn)) {
        return FC_OK;
    }
    for (k = 0; k < 3; k++) {
        const double m2 = d->nss[k] - d->ns[k] * (d->ns[k] / d->nn);
        var[k] = (m2 > 0.0 ? m2 : 0.0) / (d->nn - 1u);
        trace += var[k];
    }
    own[0] = var[0];
    own[1] = var[1];
    own[2] = var[2];
    dof = BatchVariance(&d->near_batches, d->nn, own); /* its own noise, as Python weighs it */
    if (!(trace > d->ratio * d->reference) || !Steady(d, trace, own[0] + own[1] + own[2], dof)) {
        return FC_OK;
    }
    if (poses->count > d->near_count) {
        poses->count = d->near_count;
    }
    if (poses->count >= FC_MAX_POSES) {
        d->rejected_full++;
        return FC_ERR_FULL;
    }
    p = &poses->pose[poses->count++];
    for (k = 0; k < 3; k++) {
        p->mean[k] = fc_la_to_float(d->ns[k] / d->nn + d->ref[k]);
        p->var[k] = fc_la_to_float(own[k]);
    }
    p->n = d->nn;
    p->own_noise = 1u;
    p->dof = dof;
    p->t_start_s = d->nt0;
    p->t_end_s = d->nt1;
    d->have_last = 0; /* ordinary poses do not continue a noisier one (static._grouped_poses) */
    return FC_OK;
}

/* Start a near-still run at block c. */
static void OpenNear(fc_detector *const d, const uint32_t c, const fc_poses *const poses)
{
    int k;
    d->in_near = 1;
    d->near_first = c;
    d->near_count = poses->count;
    d->covered = d->nn = d->gn = d->gblocks = d->hn = d->segments = 0u;
    memset(&d->near_batches, 0, sizeof d->near_batches);
    d->seg_dof_trace = d->seg_dof = d->seg_min = d->seg_max = 0.0;
    for (k = 0; k < 3; k++) {
        d->ns[k] = d->nss[k] = d->gs[k] = d->gss[k] = d->hs[k] = d->hss[k] = 0.0;
    }
}

#endif /* FC_WITH_NOISY_HOLDS */

/* Add (sign 1) or remove (sign −1) block j to the window's sums. */
static inline void WindowAdd(fc_detector *const d, const uint32_t j, const double sign)
{
    const fc_block *const b = Block(d, j);
    const double n = sign * BlockN(d, j);
    int k;
    d->wn += n;
    for (k = 0; k < 3; k++) {
        const double m = b->mean[k];
        d->ws[k] += n * m;
        d->wss[k] += n * m * m + sign * b->m2[k];
        d->wg[k] += n * b->gyro[k];
    }
}

/* The window's sums over blocks [lo, hi]: slid by a block at a time from the last window (by
 * CompleteBlock, the oldest block out before its slot is reused), summed afresh every window
 * length so that the rounding of the additions and removals cannot build up. */
static void Window(fc_detector *const d, const uint32_t lo, const uint32_t hi)
{
    int k;
    if (d->win_hi == 0u || lo >= d->win_fresh || lo > d->win_hi) {
        d->wn = 0.0;
        for (k = 0; k < 3; k++) {
            d->ws[k] = d->wss[k] = d->wg[k] = 0.0;
        }
        d->win_lo = d->win_hi = lo;
        d->win_fresh = lo + 2u * d->half + 1u;
    }
    for (; d->win_hi <= hi; d->win_hi++) {
        WindowAdd(d, d->win_hi, 1.0);
    }
    for (; d->win_lo < lo; d->win_lo++) {
        WindowAdd(d, d->win_lo, -1.0);
    }
}

/* Block c is still: start a run. */
static void OpenRun(fc_detector *const d, const uint32_t c)
{
    int k;
    d->in_run = 1;
    d->run_first = c;
    d->pn = 0u;
    memset(&d->run_batches, 0, sizeof d->run_batches);
    for (k = 0; k < 3; k++) {
        d->ps[k] = 0.0;
        d->pss[k] = 0.0;
    }
}

/* Add block b of n samples (sums s, ss), inside the trimmed still run, to its pose. */
static void RunAdd(fc_detector *const d, const fc_block *const b, const uint32_t n,
                   const double s[3], const double ss[3])
{
    int k;
    if (d->pn == 0u) {
        d->pt0 = b->t_first;
    }
    d->pt1 = b->t_last;
    for (k = 0; k < 3; k++) {
        d->ps[k] += s[k];
        d->pss[k] += ss[k];
    }
    d->pn += n;
    AddBatches(&d->run_batches, b, n);
}

/* Whether the gyro lets the window through: its rate across the window's gravity direction
 * (still level removed) under the gate. */
static int GyroQuiet(fc_detector *const d, const double wm[3], const double g[3],
                     const int accel_still)
{
    int k, quiet;
    double up[3], norm = 0.0, w[3], along = 0.0, perp = 0.0, inverse;
    const double gate2 = (double)d->gyro_gate * d->gyro_gate;
    if (d->gyro_level_n == 0u) {
        for (k = 0; k < 3; k++) {
            d->gyro_level[k] = g[k];
        }
    }
    for (k = 0; k < 3; k++) {
        up[k] = wm[k] + d->ref[k];
        norm += up[k] * up[k];
        w[k] = (g[k] - d->gyro_level[k]) * d->gyro_scale;
    }
    /* one square root and one division a block; the rates are compared squared */
    inverse = norm > 0.0 ? 1.0 / sqrt(norm) : 0.0;
    for (k = 0; k < 3; k++) {
        up[k] *= inverse;
        along += w[k] * up[k];
    }
    for (k = 0; k < 3; k++) {
        const double r = w[k] - along * up[k];
        perp += r * r;
    }
    quiet = perp <= gate2;
    /* The still level: a running mean over the windows whose whole rate is under the
     * gate, so that turning about gravity (let through above) does not pull it. */
    if (accel_still && quiet && perp + along * along <= gate2) {
        d->gyro_level_n++;
        inverse = 1.0 / d->gyro_level_n;
        for (k = 0; k < 3; k++) {
            d->gyro_level[k] += (g[k] - d->gyro_level[k]) * inverse;
        }
    }
    return quiet;
}

/* Judge block c with the blocks up to `newest` in the ring. */
static fc_status Judge(fc_detector *const d, const uint32_t c, const uint32_t newest,
                       fc_poses *const poses)
{
    const uint32_t lo = c >= d->half ? c - d->half : 0u;
    const uint32_t hi = c + d->half < newest ? c + d->half : newest;
    double n, wm[3], m2[3], g[3], trace = 0.0;
    int still = 0, near = 0, k;
    fc_status status = FC_OK;
    Window(d, lo, hi);
    n = d->wn;
    {   /* two divisions a block: the window's mean and its variance by reciprocals */
        const double inverse = 1.0 / n, dof_inverse = 1.0 / (n > 1.0 ? n - 1.0 : 1.0);
        for (k = 0; k < 3; k++) {
            wm[k] = d->ws[k] * inverse;
            g[k] = d->wg[k] * inverse;
            m2[k] = d->wss[k] - d->ws[k] * wm[k];
            trace += m2[k] > 0.0 ? m2[k] : 0.0;
        }
        trace *= dof_inverse;
    }
    if (n >= d->full_samples) {
        if (!d->learned) {
            d->reference = trace > d->noise_floor ? trace : d->noise_floor;
            d->learned = 1;
        }
        still = trace < d->ratio * d->reference;
#if FC_WITH_NOISY_HOLDS
        near = trace < NOISY_WINDOW_RATIO * d->ratio * d->reference;
#else
        near = still;
#endif
    }
    if (near && d->gyro_scale > 0.0f) {
        near = GyroQuiet(d, wm, g, still);
        still = still && near;
    }
    if (still && d->track) {
        /* Track the median of the still windows, as static._noise_reference takes it. */
        d->reference *= trace > d->reference ? 1.0 + TRACK_STEP : 1.0 - TRACK_STEP;
        if (d->reference < d->noise_floor) {
            d->reference = d->noise_floor;
        }
    }
    if (!still && d->in_run) {
        status = CloseRun(d, c, poses);
    }
#if FC_WITH_NOISY_HOLDS
    if (!near) {
        if (d->in_near) {
            const fc_status s = CloseNear(d, poses);
            status = status != FC_OK ? status : s;
        }
        return status;
    }
    if (!d->in_near) {
        OpenNear(d, c, poses);
    }
    near = c >= d->near_first + 2u * d->settle;
#endif
    if (still && !d->in_run) {
        OpenRun(d, c);
    }
    /* Block c − settle is inside the trimmed run [first + settle, last − settle) once c is
     * still and at least 2·settle blocks into the run (and the same for the near-still run):
     * its sums once for both. */
    still = still && c >= d->run_first + 2u * d->settle;
    if (still || (FC_WITH_NOISY_HOLDS && near)) {
        const uint32_t j = c - d->settle, count = BlockN(d, j);
        const fc_block *const b = Block(d, j);
        double s[3], ss[3];
        for (k = 0; k < 3; k++) {
            const double m = b->mean[k];
            s[k] = (double)count * m;
            ss[k] = s[k] * m + b->m2[k];
        }
#if FC_WITH_NOISY_HOLDS
        if (near) {
            NearAdd(d, b, count, s, ss);
        }
#endif
        if (still) {
            RunAdd(d, b, count, s, ss);
        }
    }
    return status;
}

static fc_status CompleteBlock(fc_detector *const d, fc_poses *const poses)
{
    fc_block *const b = &d->ring[d->slot];
    const double inverse = 1.0 / d->bn;
    const uint32_t j = d->blocks;
    /* A full window ending at the last block slides on to this one (Judge's next window):
     * the oldest out before this block can take its slot, this one in. Not for a short last
     * block (fc_detect_finish), nor when Judge sums the window afresh. */
    const int slide = d->win_hi == j && d->win_hi - d->win_lo == 2u * d->half + 1u
                      && d->win_lo + 1u < d->win_fresh && d->bn == d->length;
    int k, big;
    if (slide) {
        WindowAdd(d, d->win_lo++, -1.0);
    }
    /* All in the float range when the sums of squares are (|mean| ≤ √(Σx²/n), a scatter
     * ≤ Σx²) and the gyro sums and times are: then a plain conversion, defined. One test a
     * block; fc_la_to_float's range tests only for blocks of enormous values (the loop is
     * unswitched on it where speed is asked for, -O2 and up). */
    big = !(d->bss[0] + d->bss[1] + d->bss[2] + fabs(d->bg[0]) + fabs(d->bg[1])
            + fabs(d->bg[2]) + fabs(d->bt0) + fabs(d->bt1) < 1e38);
    for (k = 0; k < 3; k++) {
        const double m = d->bs[k] * inverse;
        const double s2 = d->bss[k] - d->bs[k] * m;
        const double g = d->bg[k] * inverse;
        b->mean[k] = big ? fc_la_to_float(m) : (float)m;
        b->m2[k] = big ? fc_la_to_float(s2 > 0.0 ? s2 : 0.0) : (float)(s2 > 0.0 ? s2 : 0.0);
        b->gyro[k] = big ? fc_la_to_float(g) : (float)g;
    }
    b->t_first = big ? fc_la_to_float(d->bt0) : (float)d->bt0;
    b->t_last = big ? fc_la_to_float(d->bt1) : (float)d->bt1;
    for (k = 0; k < 3; k++) {
        d->bs[k] = d->bss[k] = d->bg[k] = 0.0;
    }
    if (d->bn != d->length) {
        d->tail = j;
        d->tail_n = d->bn;
    }
    d->bn = 0u;
    d->blocks++;
    d->slot = d->slot + 1u < FC_DETECT_RING ? d->slot + 1u : 0u;
    if (slide) {
        WindowAdd(d, d->win_hi++, 1.0);
    }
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
    double x0, x1, x2, w0, w1, w2, q0, q1, q2;
    if (d == NULL) {
        return FC_ERR_NULL;
    }
    if (accel == NULL) {
        return FC_ERR_NULL;
    }
    if (poses == NULL) {
        return FC_ERR_NULL;
    }
    /* Without a gyro reading the sample is taken at the still level: no rotation seen. */
    if (gyro != NULL) {
        w0 = gyro[0];
        w1 = gyro[1];
        w2 = gyro[2];
    } else {
        w0 = d->gyro_level[0];
        w1 = d->gyro_level[1];
        w2 = d->gyro_level[2];
    }
    x0 = (double)accel[0] - d->ref[0];
    x1 = (double)accel[1] - d->ref[1];
    x2 = (double)accel[2] - d->ref[2];
    q0 = x0 * x0;
    q1 = x1 * x1;
    q2 = x2 * x2;
    /* One test for all seven, on the squares the sums need anyway: a NaN stays NaN through
     * the sum and an inf gives inf or NaN, and v − v is 0 only for a finite v (the squares of
     * float differences and the float gyro cannot overflow a double; t_s adds to them without
     * overflow as long as it is finite). */
    {   /* v − v is 0 or NaN: one self-comparison */
        const double v = q0 + q1 + q2 + w0 + w1 + w2 + t_s, z = v - v;
        if (z != z) {
            return FC_ERR_NONFINITE;
        }
    }
    if (d->bn == 0u) {
        if (!d->started) { /* every sum is about the first sample (ref was 0 for its test) */
            d->started = 1;
            d->ref[0] = accel[0];
            d->ref[1] = accel[1];
            d->ref[2] = accel[2];
            x0 = x1 = x2 = q0 = q1 = q2 = 0.0;
        }
        d->bt0 = t_s;
    }
    d->bs[0] += x0;
    d->bs[1] += x1;
    d->bs[2] += x2;
    d->bss[0] += q0;
    d->bss[1] += q1;
    d->bss[2] += q2;
    d->bg[0] += w0;
    d->bg[1] += w1;
    d->bg[2] += w2;
    d->bt1 = t_s;
    return ++d->bn == d->length ? CompleteBlock(d, poses) : FC_OK;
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
#if FC_WITH_NOISY_HOLDS
    if (d->in_near) {
        s = CloseNear(d, poses);
        if (s != FC_OK) {
            status = s;
        }
    }
#endif
    return status;
}

float fc_detect_reference(const fc_detector *const d)
{
    return d == NULL ? 0.0f : fc_la_to_float(d->reference);
}
