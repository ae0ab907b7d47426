#!/usr/bin/env python3
"""The C library (c/): equality with Python per class of raw data, code size, stack and state
memory, and instructions per sample.

    python3 bench/clib.py            # about a minute; writes bench/results/clib.md
    python3 bench/clib.py --fuzz 1000000   # the sample-stream fuzz target, ASan+UBSan build;
                                           # writes bench/results/clib_fuzz.md (minutes)

- Equality: fit_csv against Python on the simulated classes of tests/test_clib.py: poses found,
  largest deviation of the closed form from ``normfit.closed_form`` on Python's pose means, and
  how far the C closed form and the C refined result lie from Python's refined
  (maximum-likelihood) result, in its σ.
- Size: ``size`` of each object file of the host build (-Os), and for a Cortex-M4F
  (arm-none-eabi-gcc -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os, newlib-nano)
  per object and for a linked firmware image (examples/firmware.c, board functions stubbed):
  flash = text + data, RAM = data + bss. The M4F has single-precision hardware only: the
  double accumulation is libgcc's software double, counted in the linked image.
- Stack: GCC's -fstack-usage and -fcallgraph-info=su on the Cortex-M4F build, the deepest
  path from each entry point; the state structs' sizes from the same build.
- Instructions per sample: valgrind --tool=callgrind on the host (-O2), inclusive instructions
  of fc_apply_array_f32 and fc_detect_update over 10⁵ samples.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
C = ROOT / "c"
RESULTS = ROOT / "bench" / "results" / "clib.md"
SOURCES = ["fc_cal", "fc_linalg", "fc_ellipsoid", "fc_accel", "fc_refine", "fc_mag", "fc_detect",
           "fc_coverage"]
ARM = ["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
       "-mfloat-abi=hard", "-Os", "-std=c99", "-ffunction-sections", "-fdata-sections"]
ENTRIES = ["fc_apply_array_f32", "fc_detect_update", "fc_detect_finish", "fc_accel_closed_form",
           "fc_accel_refine", "fc_mag_fit",
           "fc_coverage_assess", "fc_moments_add", "fc_ellipsoid_solve"]
STATES = ["fc_detector", "fc_poses", "fc_moments", "fc_coverage", "fc_accel_fit_f32",
          "fc_triad_cal_f32"]


def run(command: list[str], cwd: Path | None = None) -> str:
    done = subprocess.run(command, capture_output=True, text=True, check=True, cwd=cwd)
    return done.stdout


def build(out: Path, build_type: str, flags: str = "") -> Path:
    run(["cmake", "-S", str(C), "-B", str(out), f"-DCMAKE_BUILD_TYPE={build_type}",
         f"-DCMAKE_C_FLAGS={flags}", "-DFC_BUILD_TESTS=OFF"])
    run(["cmake", "--build", str(out), "-j2"])
    return out


# --------------------------------------------------------------------------- equality

def equality(fit_csv: Path, tmp: Path) -> list[str]:
    sys.path.insert(0, str(ROOT / "src"))
    from fieldcal import cli, normfit, pipeline, read, simulate  # noqa: PLC0415
    from fieldcal.calibration import calfile  # noqa: PLC0415

    sys.path.insert(0, str(ROOT / "tests"))
    from test_clib import CLASSES, parameters  # noqa: PLC0415

    lines = ["| class | poses Python / C | scale (rel) | bias (/ radius) | angles (rad) | "
             "M (rel) | C closed form − Python refined (σ) | C refined − Python refined (σ) | "
             "C σ / Python σ |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, config in CLASSES.items():
        buffer = io.StringIO()
        simulate.write_csv(simulate.simulate(config, np.random.default_rng(3)), buffer)
        log = tmp / "log.csv"
        log.write_text(buffer.getvalue())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            poses = pipeline.detect(pipeline.reduce(read(log))).poses
            cal = tmp / f"cal{len(lines)}.json"
            cli.run(["calibrate", str(log), "-o", str(cal), "--sensors", "accel"])
        done = subprocess.run([str(fit_csv), "--closed-form"], input=buffer.getvalue(),
                              capture_output=True, text=True, check=True)
        section = json.loads(done.stdout)["sensors"]["accel"]
        done = subprocess.run([str(fit_csv)], input=buffer.getvalue(), capture_output=True,
                              text=True, check=True)
        refined_c = json.loads(done.stdout)["sensors"]["accel"]
        ordinary = np.array([p.mean for p in poses if not p.own_noise])
        want = normfit.closed_form(ordinary, 9.80665)
        model = section["model"]
        angles = np.array([model["nonorthogonality"][k] for k in ("alpha", "beta", "gamma")])
        radius = float(np.max(want.scale)) * 9.80665
        matrix = np.array(section["correction"]["matrix"])
        refined = calfile.read(cal)["sensors"]["accel"]
        theta, ref = parameters(section, "model"), parameters(refined, "model")
        sigma = parameters(refined, "uncertainty")
        ratio = parameters(refined_c, "uncertainty") / sigma
        lines.append(
            f"| {name} | {len(poses)} / {section['quality']['coverage']['poses']} | "
            f"{np.max(np.abs(np.array(model['scale']) / want.scale - 1)):.1e} | "
            f"{np.max(np.abs(np.array(model['bias']) - want.bias)) / radius:.1e} | "
            f"{np.max(np.abs(angles - [want.alpha, want.beta, want.gamma])):.1e} | "
            f"{np.max(np.abs(matrix - want.correction)) / np.abs(want.correction).max():.1e} | "
            f"{np.max(np.abs(theta - ref) / sigma):.2f} | "
            f"{np.max(np.abs(parameters(refined_c, 'model') - ref) / sigma):.3f} | "
            f"{ratio.min():.3f}–{ratio.max():.3f} |")
    return lines


# --------------------------------------------------------------------------- size

def host_sizes(lib: Path) -> list[str]:
    text = run(["size", str(lib)])
    lines = ["| object | text | data | bss |", "|---|---|---|---|"]
    total = [0, 0, 0]
    for row in text.splitlines()[1:]:
        parts = row.split()
        if len(parts) >= 6:
            values = [int(v) for v in parts[:3]]
            total = [a + b for a, b in zip(total, values, strict=True)]
            lines.append(f"| {parts[5].removesuffix('.c.o')} | " +
                         " | ".join(str(v) for v in values) + " |")
    lines.append("| **total** | " + " | ".join(f"**{v}**" for v in total) + " |")
    return lines


STUB = r"""
#include "firmware.h"
int board_read_imu(double *t, float a[3], float g[3]) { (void)t; (void)a; (void)g; return 0; }
void board_prompt(const char *m, const char *d) { (void)m; (void)d; }
void board_store(const fc_triad_cal_f32 *c) { (void)c; }
static fc_triad_cal_f32 cal;
int main(void)
{
    const float raw[3] = {0, 0, 1};
    float out[3];
    firmware_calibrate(100.0, 1.0f, &cal);
    firmware_apply(&cal, raw, out);
    return (int)out[0];
}
"""

SIZES = "\n".join(f"const unsigned size_{name} = sizeof({name});" for name in STATES)


def arm(tmp: Path) -> tuple[list[str], list[str], list[str]]:
    objects, size_lines = [], ["| object | text | data | bss |", "|---|---|---|---|"]
    include = ["-I", str(C / "include"), "-I", str(C / "src"), "-I", str(C / "examples")]
    for name in SOURCES:
        obj = tmp / f"{name}.o"
        run([*ARM, *include, "-fstack-usage", "-fcallgraph-info=su", "-c",
             str(C / "src" / f"{name}.c"), "-o", str(obj)], cwd=tmp)
        objects.append(obj)
        size_lines.append(f"| {name} | " + " | ".join(str(v) for v in arm_size(obj)) + " |")
    for name, text in (("firmware", None), ("stub", STUB), ("sizes", SIZES)):
        source = C / "examples" / "firmware.c" if text is None else tmp / f"{name}.c"
        if text is not None:
            source.write_text('#include "fieldcal/fieldcal.h"\n#include "firmware.h"\n' + text)
        run([*ARM, *include, "-fstack-usage", "-fcallgraph-info=su", "-c", str(source),
             "-o", str(tmp / f"{name}.o")], cwd=tmp)
    image = tmp / "firmware.elf"
    run([*ARM, "--specs=nano.specs", "--specs=nosys.specs", "-Wl,--gc-sections",
         *[str(o) for o in objects], str(tmp / "firmware.o"), str(tmp / "stub.o"),
         "-lm", "-o", str(image)])
    t, d, b = arm_size(image)
    nano = tmp / "empty.elf"
    (tmp / "empty.c").write_text("int main(void) { return 0; }\n")
    run([*ARM, "--specs=nano.specs", "--specs=nosys.specs", "-Wl,--gc-sections",
         str(tmp / "empty.c"), "-o", str(nano)])
    et, ed, eb = arm_size(nano)
    size_lines += ["",
                   f"Linked firmware image (examples/firmware.c: detector, coverage, closed form, "
                   f"refinement, "
                   f"apply; libgcc soft double and newlib-nano): flash {t + d} B, RAM "
                   f"{d + b} B static; an empty main() with the same libraries: flash "
                   f"{et + ed} B, RAM {ed + eb} B; so fieldcal adds **{t + d - et - ed} B of "
                   f"flash** and **{d + b - ed - eb} B of static RAM** (the firmware's detector "
                   "and pose store)."]
    state = ["| struct | bytes (Cortex-M4F) |", "|---|---|"]
    for name in STATES:
        value = read_constant(tmp / "sizes.o", f"size_{name}")
        state.append(f"| {name} | {value} |")
    return size_lines, stack_lines(tmp), state


def arm_size(path: Path) -> tuple[int, int, int]:
    """text, data and bss of an object or image."""
    t, d, b = run(["arm-none-eabi-size", str(path)]).splitlines()[1].split()[:3]
    return int(t), int(d), int(b)


def read_constant(obj: Path, symbol: str) -> int:
    """The value of a ``const unsigned`` in its own data section (little-endian)."""
    dump = run(["arm-none-eabi-objdump", "-s", "-j", f".rodata.{symbol}", str(obj)])
    words = [line.split()[1] for line in dump.splitlines() if re.match(r"^ [0-9a-f]{4} ", line)]
    return int.from_bytes(bytes.fromhex(words[0]), "little")


def stack_lines(tmp: Path) -> list[str]:
    frames: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    for ci in tmp.glob("*.ci"):
        text = ci.read_text()
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
            match = re.search(r"(\d+) bytes", label)
            name = title.split(":")[-1]
            if match:
                frames[name] = max(frames.get(name, 0), int(match.group(1)))
        for source, target in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"',
                                         text):
            edges.setdefault(source.split(":")[-1], set()).add(target.split(":")[-1])

    def deepest(name: str, seen: frozenset[str]) -> int:
        if name in seen:
            return 0
        below = [deepest(callee, seen | {name}) for callee in edges.get(name, ())]
        return frames.get(name, 0) + max(below, default=0)

    lines = ["| entry point | deepest stack (B, Cortex-M4F -Os, libgcc/libm calls not counted) |",
             "|---|---|"]
    lines += [f"| {name} | {deepest(name, frozenset())} |" for name in ENTRIES]
    return lines


# --------------------------------------------------------------------------- instructions

CALLGRIND_MAIN = r"""
#include <stdio.h>
#include "fieldcal/fieldcal.h"
#define N 100000
static float raw[3 * N], out[3 * N];
static fc_detector d;
static fc_poses poses;
/* fc_apply_f32, the static inline one-sample form, in a loop of its own. */
__attribute__((noinline)) static void apply_inline(const fc_triad_cal_f32 *cal, const float *r,
                                                   float *o)
{
    long i;
    for (i = 0; i < N; i++) {
        fc_apply_f32(cal, r + 3 * i, o + 3 * i);
    }
}
int main(void)
{
    const fc_triad_cal_f32 cal = {FC_CAL_VERSION, {{1.01f, 0, 0.02f}, {0.01f, 0.99f, 0.03f},
                                  {0, 0, 1.02f}}, {0.1f, 0.2f, 0.3f}};
    fc_detect_cfg cfg = fc_detect_default_cfg;
    const float gyro[3] = {0.001f, 0.0f, 0.0f};
    unsigned long seed = 1;
    long i;
    for (i = 0; i < 3 * N; i++) {
        seed = (seed * 1103515245ul + 12345ul) & 0x7ffffffful;
        raw[i] = (i % 3 == 2 ? 9.8f : 0.0f) + (float)seed * 1e-11f;
    }
    fc_apply_array_f32(&cal, raw, out, N);
    apply_inline(&cal, raw, out);
    cfg.gyro_rad_s_per_unit = 1.0f;
    fc_detect_init(&d, &cfg);
    for (i = 0; i < N; i++) {
        fc_detect_update(&d, i * 0.01, raw + 3 * i, gyro, &poses);
    }
    fc_detect_finish(&d, &poses);
    printf("%u %g\n", poses.count, out[0]);
    return 0;
}
"""


def instructions(lib: Path, tmp: Path) -> list[str]:
    source = tmp / "cg.c"
    source.write_text(CALLGRIND_MAIN)
    binary = tmp / "cg"
    run(["cc", "-std=gnu99", "-O2", "-g", "-I", str(C / "include"), str(source), str(lib), "-lm",
         "-o", str(binary)])
    out = tmp / "callgrind.out"
    run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(binary)])
    annotated = run(["callgrind_annotate", "--inclusive=yes", str(out)])
    lines = ["| function | instructions per sample (host x86-64, -O2) |", "|---|---|"]
    for name in ("apply_inline", "fc_apply_array_f32", "fc_detect_update"):
        match = re.search(r"^\s*([\d,]+) .*\b" + name + r"\b", annotated, re.M)
        count = int(match.group(1).replace(",", "")) if match else 0
        label = "fc_apply_f32 (inline, in a loop)" if name == "apply_inline" else name
        lines.append(f"| {label} | {count / 100000:.1f} |")
    return lines


def fuzz(count: int) -> None:
    """c/tests/fuzz_stream.c's driver, built with the sanitizers: ``count`` mutated streams."""
    with tempfile.TemporaryDirectory() as name:
        out = Path(name)
        run(["cmake", "-S", str(C), "-B", str(out), "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
             "-DFC_SANITIZE=ON"])
        run(["cmake", "--build", str(out), "-j2", "--target", "fuzz_stream"])
        start = time.monotonic()
        done = subprocess.run([str(out / "fuzz_stream"), str(count)], capture_output=True,
                              text=True, check=False)
        seconds = time.monotonic() - start
    report = ["# fieldcal-c: the sample-stream fuzz target", "",
              f"`python3 bench/clib.py --fuzz {count}` at {git_commit()}, "
              f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC.", "",
              "c/tests/fuzz_stream.c (LLVMFuzzerTestOneInput: bytes as (Δt, accel, gyro) float32 "
              "samples into the detector and the moments, then coverage, closed form, refinement "
              "and the magnetometer fit), built with AddressSanitizer and "
              "UndefinedBehaviorSanitizer with float-cast-overflow (-fno-sanitize-recover: a "
              "finding aborts). Its driver "
              "mutates a valid 14-pose stream (bit flips, bytes, NaN/inf/huge/subnormal floats, "
              "truncation, prefixes) with a fixed seed.", "",
              f"- exit status: {done.returncode} ({'clean' if done.returncode == 0 else 'FAILED'})",
              f"- {done.stdout.strip()}".replace("\n", "; "),
              f"- {seconds:.0f} s on the shared 2-core machine"]
    if done.returncode != 0:
        report += ["", "```", done.stderr[-3000:], "```"]
    (RESULTS.parent / "clib_fuzz.md").write_text("\n".join(report) + "\n")
    print("\n".join(report))


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--fuzz":
        fuzz(int(sys.argv[2]))
        return
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        release = build(tmp / "release", "Release")
        small = build(tmp / "small", "MinSizeRel")
        report = ["# fieldcal-c: equality with Python, size, memory, instructions",
                  "", f"`python3 bench/clib.py` at {git_commit()}, "
                  f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC.", "",
                  "## Equality with Python (fit_csv on simulated classes)", "",
                  "Closed form against `normfit.closed_form` on the same pose means (C poses = "
                  "Python's ordinary poses: the C detector has no noisier-hold test), and the "
                  "C closed form's and C refined result's distances from Python's refined result "
                  "in that result's 1σ (worst parameter), and the ratio of the 1σ.", ""]
        report += equality(release / "fit_csv", tmp)
        report += ["", "## Code size, host (x86-64, -Os, `size libfieldcal.a`)", ""]
        report += host_sizes(small / "libfieldcal.a")
        if shutil.which("arm-none-eabi-gcc"):
            arm_dir = tmp / "arm"
            arm_dir.mkdir()
            sizes, stacks, states = arm(arm_dir)
            report += ["", "## Cortex-M4F (arm-none-eabi-gcc -Os, newlib-nano)", ""] + sizes
            report += ["", "## Stack", ""] + stacks
            report += ["", "## State (caller-owned structs)", ""] + states
        else:
            report += ["", "arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi "
                       "libnewlib-arm-none-eabi): no Cortex-M4F figures."]
        if shutil.which("valgrind"):
            report += ["", "## Instructions per sample", ""] + instructions(
                release / "libfieldcal.a", tmp)
    RESULTS.write_text("\n".join(report) + "\n")
    print(RESULTS.read_text())


if __name__ == "__main__":
    main()
