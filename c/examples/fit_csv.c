/**
 * @file fit_csv.c
 * @brief Host example: stream a CSV (header t,ax,ay,az[,gx,gy,gz]) from stdin through the
 * detector and the accelerometer fit; print the calibration as JSON in the calibration-file
 * layout (sensors.accel). Exit 0 ok, 2 unusable input or arguments, 3 calibration refused.
 *
 *   fit_csv [--gravity M_S2] [--rate HZ] [--gyro-units rad/s|deg/s|none]
 *           [--noise-reference RAW2] [--ratio R] [--poses-csv FILE] < log.csv > cal.json
 *   fit_csv --points [--gravity M_S2] < points.csv > cal.json
 *
 * By default the closed form is refined (maximum likelihood, as the CLI); --closed-form stops
 * at the closed form.
 *
 * --points: every row (ax,ay,az; t optional) is one static observation, streamed into the
 * ellipsoid moments without a pose store (a point set, as Magneto reads it).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fieldcal/fieldcal.h"

#define LINE_MAX_CHARS 4096
#define MAX_COLUMNS 64
/* Rows read before the detector starts: the rate comes from them (recording.CHUNK_ROWS, the
 * first chunk pipeline.reduce takes it from), the LSB from the first QUANTUM_ROWS (static.py). */
#define HEAD_ROWS 50000
#define QUANTUM_ROWS 5000

typedef struct {
    double t;
    float a[3], g[3];
} Row;

static Row head[HEAD_ROWS];
static double scratch[HEAD_ROWS];

static int Fail(const int code, const char *const message, const long line)
{
    if (line > 0) {
        fprintf(stderr, "error: line %ld: %s\n", line, message);
    } else {
        fprintf(stderr, "error: %s\n", message);
    }
    return code;
}

static int CompareDouble(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Column index of each wanted name in the header, -1 when absent. */
static int ParseHeader(char *line, int index[7])
{
    static const char *const names[7] = {"t", "ax", "ay", "az", "gx", "gy", "gz"};
    int column = 0, k;
    char *field = line;
    for (k = 0; k < 7; k++) {
        index[k] = -1;
    }
    while (field != NULL && column < MAX_COLUMNS) {
        char *next = strchr(field, ',');
        size_t len;
        if (next != NULL) {
            *next++ = '\0';
        }
        len = strcspn(field, "\r\n");
        field[len] = '\0';
        while (*field == ' ') {
            field++;
        }
        for (k = 0; k < 7; k++) {
            if (strcmp(field, names[k]) == 0 && index[k] < 0) {
                index[k] = column;
            }
        }
        field = next;
        column++;
    }
    return column;
}

/* 1 for a row read, 0 for a blank line, -1 for a bad one. */
static int ParseRow(char *line, const int index[7], const int gyro, Row *const row)
{
    double v[MAX_COLUMNS];
    int column = 0, k;
    char *p = line;
    if (line[strspn(line, " \r\n")] == '\0') {
        return 0;
    }
    while (column < MAX_COLUMNS) {
        char *end;
        v[column] = strtod(p, &end);
        if (end == p) {
            return -1;
        }
        column++;
        while (*end == ' ') {
            end++;
        }
        if (*end == ',') {
            p = end + 1;
        } else if (*end == '\0' || *end == '\r' || *end == '\n') {
            break;
        } else {
            return -1;
        }
    }
    for (k = 0; k < (gyro ? 7 : 4); k++) {
        /* finite, and for the samples within float32 (the library's interface) */
        if (index[k] >= column || !(v[index[k]] - v[index[k]] == 0.0)
            || (k > 0 && !(fabs(v[index[k]]) <= 3.4028234663852886e38))) {
            return -1;
        }
    }
    row->t = v[index[0]];
    for (k = 0; k < 3; k++) {
        row->a[k] = (float)v[index[1 + k]];
        row->g[k] = gyro ? (float)v[index[4 + k]] : 0.0f;
    }
    return 1;
}

/* static._quantum: per axis, the smallest positive step between sorted values when it is far
 * coarser than float rounding, else 0. */
static double Quantum(size_t rows, const int axis)
{
    size_t i;
    rows = rows < QUANTUM_ROWS ? rows : QUANTUM_ROWS;
    double smallest = 0.0, largest = 0.0;
    for (i = 0; i < rows; i++) {
        scratch[i] = head[i].a[axis];
        if (fabs(scratch[i]) > largest) {
            largest = fabs(scratch[i]);
        }
    }
    qsort(scratch, rows, sizeof scratch[0], CompareDouble);
    for (i = 1; i < rows; i++) {
        const double step = scratch[i] - scratch[i - 1];
        if (step > 0.0 && (smallest == 0.0 || step < smallest)) {
            smallest = step;
        }
    }
    return smallest > 1e-9 * (largest > 1e-300 ? largest : 1e-300) ? smallest : 0.0;
}

/* pipeline._rate_from_stamps: 1 / median step, or, when stamps come in bursts (median under
 * half the mean), 1 / mean step over the steps up to ten times the 0.9 quantile of the positive
 * ones. 0 when time does not advance. */
static double Rate(const size_t rows)
{
    size_t n, positive = 0, kept = 0;
    double median, typical, sum = 0.0, mean;
    for (n = 1; n < rows; n++) {
        scratch[n - 1] = head[n].t - head[n - 1].t;
    }
    qsort(scratch, rows - 1, sizeof scratch[0], CompareDouble);
    median = (rows - 1) % 2 ? scratch[(rows - 1) / 2]
                            : 0.5 * (scratch[(rows - 1) / 2 - 1] + scratch[(rows - 1) / 2]);
    for (n = 0; n < rows - 1; n++) {
        positive += scratch[n] > 0.0;
    }
    if (positive == 0) {
        return 0.0f;
    }
    {   /* np.quantile's linear interpolation over the positive steps (the sorted tail) */
        const size_t first = rows - 1 - positive;
        const double position = 0.9 * (double)(positive - 1);
        const size_t low = (size_t)position;
        const size_t high = low + 1 < positive ? low + 1 : positive - 1;
        typical = scratch[first + low]
                  + (position - (double)low) * (scratch[first + high] - scratch[first + low]);
    }
    for (n = 0; n < rows - 1; n++) {
        if (scratch[n] <= 10.0 * typical) {
            sum += scratch[n];
            kept++;
        }
    }
    mean = kept > 0 && sum > 0.0 ? sum / (double)kept : 1e300;
    return median < 0.5 * mean ? 1.0 / mean : 1.0 / median;
}

static void PrintVector(const float v[3])
{
    printf("[%.9g, %.9g, %.9g]", v[0], v[1], v[2]);
}

static const char *const VERDICTS[3] = {"good", "marginal", "insufficient"};

static void PrintJson(const fc_accel_fit_f32 *const fit, const fc_poses *const poses,
                      const float gravity, const uint32_t points, const fc_coverage *const cov)
{
    uint32_t i;
    printf("{\n  \"fieldcal\": 1,\n  \"software\": \"fieldcal-c fit_csv\",\n");
    printf("  \"sensors\": {\n    \"accel\": {\n");
    printf("      \"reference_norm\": %.9g,\n", gravity);
    printf("      \"correction\": {\"matrix\": [");
    for (i = 0; i < 3; i++) {
        PrintVector(fit->cal.m[i]);
        printf(i < 2 ? ", " : "");
    }
    printf("], \"offset\": ");
    PrintVector(fit->cal.b);
    printf("},\n      \"model\": {\"bias\": ");
    PrintVector(fit->bias);
    printf(", \"scale\": ");
    PrintVector(fit->scale);
    printf(", \"nonorthogonality\": {\"alpha\": %.9g, \"beta\": %.9g, \"gamma\": %.9g}},\n",
           fit->alpha, fit->beta, fit->gamma);
    if (poses == NULL) {
        printf("      \"quality\": {\"residual\": null, \"coverage\": {\"poses\": %u}}\n",
               (unsigned)points);
        printf("    }\n  }\n}\n");
        return;
    }
    if (fit->birge_ratio > 0.0f) {
        printf("      \"uncertainty\": {\"bias\": ");
        PrintVector(fit->sigma);
        printf(", \"scale\": ");
        PrintVector(fit->sigma + 3);
        printf(", \"nonorthogonality\": {\"alpha\": %.9g, \"beta\": %.9g, \"gamma\": %.9g}},\n",
               fit->sigma[6], fit->sigma[7], fit->sigma[8]);
    }
    printf("      \"intervals\": [");
    for (i = 0; i < poses->count; i++) {
        printf("%s[%.9g, %.9g]", i ? ", " : "", poses->pose[i].t_start_s,
               poses->pose[i].t_end_s);
    }
    printf("],\n      \"quality\": {\"residual\": {\"rms\": %.9g, \"max_abs\": %.9g}, "
           "\"coverage\": {\"poses\": %u, \"condition_number\": %.9g, \"verdict\": \"%s\"}}\n",
           fit->residual_rms, fit->residual_max_abs, (unsigned)poses->count,
           cov->condition_number, VERDICTS[cov->verdict]);
    printf("    }\n  }\n}\n");
}

static int WritePoses(const char *const path, const fc_poses *const poses)
{
    uint32_t i;
    FILE *f = fopen(path, "w");
    if (f == NULL) {
        return 0;
    }
    fprintf(f, "t_start,t_end,n,mx,my,mz,vx,vy,vz,own_noise,dof\n");
    for (i = 0; i < poses->count; i++) {
        const fc_pose_f32 *const p = &poses->pose[i];
        fprintf(f, "%.9g,%.9g,%u,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%u,%u\n", p->t_start_s,
                p->t_end_s, (unsigned)p->n, p->mean[0], p->mean[1], p->mean[2], p->var[0],
                p->var[1], p->var[2], (unsigned)p->own_noise, (unsigned)p->dof);
    }
    return fclose(f) == 0;
}

/* --points: each row one observation, straight into the moments. */
static int FitPoints(char *line, int index[7], const float gravity)
{
    static fc_moments moments;
    fc_quadric q;
    fc_accel_fit_f32 fit;
    double m[3][3];
    Row row;
    long lineno = 1;
    fc_status status;
    if (index[1] < 0 || index[2] < 0 || index[3] < 0) {
        return Fail(2, "the header lacks ax, ay or az", 1);
    }
    if (index[0] < 0) { /* no time column: read column 0 as t, ignored */
        index[0] = index[1];
    }
    fc_moments_init(&moments);
    while (fgets(line, LINE_MAX_CHARS, stdin) != NULL) {
        lineno++;
        const int r = ParseRow(line, index, 0, &row);
        if (r < 0) {
            return Fail(2, "not a row of finite numbers (float32) for ax,ay,az", lineno);
        }
        if (r > 0) {
            fc_moments_add(&moments, row.a);
        }
    }
    status = fc_ellipsoid_solve(&moments, &q);
    if (status == FC_OK) {
        status = fc_accel_from_quadric(&q, gravity, &fit, m);
    }
    if (status != FC_OK) {
        fprintf(stderr, "error: calibration refused (%u points): %s\n", (unsigned)moments.n,
                fc_status_name(status));
        return 3;
    }
    PrintJson(&fit, NULL, gravity, moments.n, NULL);
    return 0;
}

/* What the command line asks for. */
typedef struct {
    fc_detect_cfg cfg;
    float gravity;
    double rate;
    const char *poses_csv;
    int points, closed_form;
} Options;

/* 0 when the arguments are usable, else the exit status (the message printed). */
static int ParseArgs(const int argc, char **argv, Options *const o)
{
    const char *gyro_units = "rad/s";
    int i;
    o->cfg = fc_detect_default_cfg;
    o->gravity = 9.80665f;
    o->rate = 0.0;
    o->poses_csv = NULL;
    o->points = o->closed_form = 0;
    for (i = 1; i < argc; i++) {
        const char *const value = i + 1 < argc ? argv[i + 1] : NULL;
        char *end = NULL;
        double x = value != NULL ? strtod(value, &end) : 0.0;
        /* a number a float holds (the settings are float32) */
        const int number = value != NULL && end != value && *end == '\0' && x - x == 0.0
                           && x < 3e38 && x > -3e38;
        if (strcmp(argv[i], "--points") == 0 || strcmp(argv[i], "--closed-form") == 0) {
            *(argv[i][2] == 'p' ? &o->points : &o->closed_form) = 1;
            continue;
        }
        if (strcmp(argv[i], "--poses-csv") == 0 && value != NULL) {
            o->poses_csv = value;
        } else if (strcmp(argv[i], "--gyro-units") == 0 && value != NULL) {
            gyro_units = value;
        } else if (strcmp(argv[i], "--gravity") == 0 && number && x > 0) {
            o->gravity = (float)x;
        } else if (strcmp(argv[i], "--rate") == 0 && number && x > 0) {
            o->rate = x;
        } else if (strcmp(argv[i], "--noise-reference") == 0 && number && x >= 0) {
            o->cfg.noise_reference = (float)x;
        } else if (strcmp(argv[i], "--ratio") == 0 && number && x >= 0) {
            o->cfg.threshold_ratio = (float)x;
        } else {
            return Fail(2, "usage: fit_csv [--points] [--closed-form] [--gravity M_S2] "
                           "[--rate HZ] [--gyro-units rad/s|deg/s|none] [--noise-reference "
                           "RAW2] [--ratio R] [--poses-csv FILE] < log.csv", 0);
        }
        i++;
    }
    if (strcmp(gyro_units, "rad/s") == 0) {
        o->cfg.gyro_rad_s_per_unit = 1.0f;
    } else if (strcmp(gyro_units, "deg/s") == 0) {
        o->cfg.gyro_rad_s_per_unit = 0.0174532925f;
    } else if (strcmp(gyro_units, "none") != 0) {
        return Fail(2, "--gyro-units must be rad/s, deg/s or none", 0);
    }
    return 0;
}

/* The rest of stdin through the detector, after the head; 0 or the exit status. */
static int StreamRest(char *line, const int index[7], const int gyro, Row last, long lineno,
                      fc_detector *const detector, fc_poses *const poses)
{
    Row row;
    while (fgets(line, LINE_MAX_CHARS, stdin) != NULL) {
        const int r = ParseRow(line, index, gyro, &row);
        lineno++;
        if (r < 0) {
            return Fail(2, "not a row of finite numbers (float32 for the samples) for t,ax,ay,az[,gx,gy,gz]", lineno);
        }
        if (r == 0) {
            continue;
        }
        if (!(row.t >= last.t)) {
            return Fail(2, "time goes backwards", lineno);
        }
        fc_detect_update(detector, row.t, row.a, gyro ? row.g : NULL, poses);
        last = row;
    }
    return 0;
}

/* Coverage, closed form and (unless --closed-form) refinement; prints the file; the exit
 * status. */
static int Fit(const fc_poses *const poses, const Options *const o)
{
    fc_accel_fit_f32 fit;
    fc_coverage cov;
    uint32_t n;
    fc_status status = fc_coverage_assess(poses, &cov);
    for (n = 0; status == FC_OK && n < cov.advice_count; n++) {
        fprintf(stderr, "advice: hold the device with %s\n", fc_canonical_names[cov.advice[n]]);
    }
    if (status == FC_OK && cov.verdict == FC_VERDICT_INSUFFICIENT) {
        fprintf(stderr, "error: calibration refused: the %u poses cover the orientations "
                "insufficiently (cond(H) = %.1f; good is < 5, refused above 20, at least 12 "
                "poses)\n", (unsigned)poses->count, cov.condition_number);
        return 3;
    }
    status = fc_accel_closed_form(poses, o->gravity, &fit);
    if (status == FC_OK && !o->closed_form) {
        status = fc_accel_refine(poses, o->gravity, &fit);
        if (status == FC_ERR_NOT_CONVERGED) {
            fprintf(stderr, "warning: the refinement stopped after 100 iterations without "
                    "converging; its result may be off\n");
            status = FC_OK;
        }
    }
    if (status != FC_OK) {
        fprintf(stderr, "error: calibration refused (%u poses found): %s\n",
                (unsigned)poses->count, fc_status_name(status));
        return 3;
    }
    PrintJson(&fit, poses, o->gravity, poses->count, &cov);
    return 0;
}

int main(int argc, char **argv)
{
    static char line[LINE_MAX_CHARS];
    static fc_poses poses;
    static fc_detector detector;
    Options o;
    int index[7], gyro, i, r;
    size_t rows = 0, n;
    long lineno = 1;

    r = ParseArgs(argc, argv, &o);
    if (r != 0) {
        return r;
    }
    if (fgets(line, sizeof line, stdin) == NULL) {
        return Fail(2, "empty input: expected a CSV with the header t,ax,ay,az[,gx,gy,gz]", 0);
    }
    ParseHeader(line, index);
    if (o.points) {
        return FitPoints(line, index, o.gravity);
    }
    if (index[0] < 0 || index[1] < 0 || index[2] < 0 || index[3] < 0) {
        return Fail(2, "the header lacks t, ax, ay or az: expected t,ax,ay,az[,gx,gy,gz] (a "
                       "point set without time: give --points)", 1);
    }
    gyro = index[4] >= 0 && index[5] >= 0 && index[6] >= 0;
    if (!gyro) {
        o.cfg.gyro_rad_s_per_unit = 0.0f;
    }
    while (rows < HEAD_ROWS && fgets(line, sizeof line, stdin) != NULL) {
        lineno++;
        r = ParseRow(line, index, gyro, &head[rows]);
        if (r < 0) {
            return Fail(2, "not a row of finite numbers (float32 for the samples) for t,ax,ay,az[,gx,gy,gz]", lineno);
        }
        if (r > 0 && rows > 0 && !(head[rows].t >= head[rows - 1].t)) {
            return Fail(2, "time goes backwards", lineno);
        }
        rows += (size_t)r;
    }
    if (rows < 2) {
        return Fail(2, "fewer than two samples", 0);
    }
    o.cfg.rate_hz = o.rate > 0.0 ? o.rate : Rate(rows);
    if (!(o.cfg.rate_hz > 0.0)) {
        return Fail(2, "the time column does not advance: give --rate", 0);
    }
    o.cfg.noise_floor = 0.0f;
    for (i = 0; i < 3; i++) { /* static._noise_reference's floor: a 1-LSB flicker is noise */
        const double q = Quantum(rows, i);
        o.cfg.noise_floor += (float)(q * q / 4.0);
    }
    if (fc_detect_init(&detector, &o.cfg) != FC_OK) {
        return Fail(2, "the sample rate and window give a detector the library cannot hold "
                       "(FC_DETECT_RING)", 0);
    }
    for (n = 0; n < rows; n++) {
        fc_detect_update(&detector, head[n].t, head[n].a, gyro ? head[n].g : NULL, &poses);
    }
    r = StreamRest(line, index, gyro, head[rows - 1], lineno, &detector, &poses);
    if (r != 0) {
        return r;
    }
    if (fc_detect_finish(&detector, &poses) == FC_ERR_FULL) {
        fprintf(stderr, "warning: more than %d poses: the later ones were dropped\n",
                FC_MAX_POSES);
    }
    if (o.poses_csv != NULL && !WritePoses(o.poses_csv, &poses)) {
        return Fail(2, "cannot write the --poses-csv file", 0);
    }
    return Fit(&poses, &o);
}
