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
- Instructions per sample: valgrind --tool=callgrind on the host (the library as CMake's
  Release builds it, -O3, with -g; the harness -O2), inclusive instructions of
  fc_apply_array_f32 and fc_detect_update over 10⁵ samples, and the detector's split by the
  source function each instruction comes from (inlined helpers counted as themselves).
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


def build(out: Path, build_type: str, *options: str) -> Path:
    run(["cmake", "-S", str(C), "-B", str(out), f"-DCMAKE_BUILD_TYPE={build_type}",
         "-DFC_BUILD_TESTS=OFF", *options])
    run(["cmake", "--build", str(out), "-j2"])
    return out


# --------------------------------------------------------------------------- equality

def equality(fit_csv: Path, tmp: Path) -> list[str]:
    sys.path.insert(0, str(ROOT / "src"))
    from fieldcal import cli, normfit, pipeline, read, simulate  # noqa: PLC0415
    from fieldcal.calibration import calfile  # noqa: PLC0415

    sys.path.insert(0, str(ROOT / "tests"))
    from test_clib import CLASSES, parameters  # noqa: PLC0415

    lines = ["| class | poses (noisier holds) Python / C | scale (rel) | bias (/ radius) | "
             "angles (rad) | M (rel) | C closed form − Python refined (σ) | "
             "C refined − Python refined (σ) | C σ / Python σ |",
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
        done = subprocess.run([str(fit_csv), "--closed-form", "--poses-csv",
                               str(tmp / "poses.csv")], input=buffer.getvalue(),
                              capture_output=True, text=True, check=True)
        own_c = int(np.loadtxt(tmp / "poses.csv", delimiter=",", skiprows=1, ndmin=2)[:, 9].sum())
        section = json.loads(done.stdout)["sensors"]["accel"]
        done = subprocess.run([str(fit_csv)], input=buffer.getvalue(), capture_output=True,
                              text=True, check=True)
        refined_c = json.loads(done.stdout)["sensors"]["accel"]
        want = normfit.closed_form(np.array([p.mean for p in poses]), 9.80665)
        model = section["model"]
        angles = np.array([model["nonorthogonality"][k] for k in ("alpha", "beta", "gamma")])
        radius = float(np.max(want.scale)) * 9.80665
        matrix = np.array(section["correction"]["matrix"])
        refined = calfile.read(cal)["sensors"]["accel"]
        theta, ref = parameters(section, "model"), parameters(refined, "model")
        sigma = parameters(refined, "uncertainty")
        ratio = parameters(refined_c, "uncertainty") / sigma
        lines.append(
            f"| {name} | {len(poses)} ({sum(p.own_noise for p in poses)}) / "
            f"{section['quality']['coverage']['poses']} ({own_c}) | "
            f"{np.max(np.abs(np.array(model['scale']) / want.scale - 1)):.1e} | "
            f"{np.max(np.abs(np.array(model['bias']) - want.bias)) / radius:.1e} | "
            f"{np.max(np.abs(angles - [want.alpha, want.beta, want.gamma])):.1e} | "
            f"{np.max(np.abs(matrix - want.correction)) / np.abs(want.correction).max():.1e} | "
            f"{np.max(np.abs(theta - ref) / sigma):.2f} | "
            f"{np.max(np.abs(parameters(refined_c, 'model') - ref) / sigma):.3f} | "
            f"{ratio.min():.3f}–{ratio.max():.3f} |")
    return lines


def uneven_seeds(fit_csv: Path, tmp: Path, seeds: range = range(1, 21)) -> list[str]:
    """The "uneven noise" class over several seeds: the same poses (and noisier holds) as
    Python, and the refined result's distance from Python's in its 1σ."""
    from test_clib import CLASSES, parameters  # noqa: PLC0415

    from fieldcal import cli, pipeline, read, simulate  # noqa: PLC0415
    from fieldcal.calibration import calfile  # noqa: PLC0415

    same, distances = 0, []
    for seed in seeds:
        buffer = io.StringIO()
        simulate.write_csv(simulate.simulate(CLASSES["uneven noise"],
                                             np.random.default_rng(seed)), buffer)
        log, cal = tmp / "seed.csv", tmp / f"seed{seed}.json"
        log.write_text(buffer.getvalue())
        cal.unlink(missing_ok=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            poses = pipeline.detect(pipeline.reduce(read(log))).poses
            cli.run(["calibrate", str(log), "-o", str(cal), "--sensors", "accel"])
        done = subprocess.run([str(fit_csv), "--poses-csv", str(tmp / "seed-poses.csv")],
                              input=buffer.getvalue(), capture_output=True, text=True,
                              check=True)
        found = np.loadtxt(tmp / "seed-poses.csv", delimiter=",", skiprows=1, ndmin=2)
        same += int(len(found) == len(poses)
                    and np.array_equal(found[:, 2], [p.n for p in poses])
                    and np.array_equal(found[:, 9], [p.own_noise for p in poses]))
        want = calfile.read(cal)["sensors"]["accel"]
        got = json.loads(done.stdout)["sensors"]["accel"]
        distances.append(float(np.max(np.abs(parameters(got, "model")
                                             - parameters(want, "model"))
                                      / parameters(want, "uncertainty"))))
    worst = int(np.argmax(distances))
    return [f"\"uneven noise\" over seeds {seeds.start}–{seeds.stop - 1}: the same poses, "
            f"noisier holds and sample counts as Python in {same} of {len(seeds)}; the C "
            f"refined result {min(distances):.3f}–{max(distances):.3f}σ from Python's (median "
            f"{float(np.median(distances)):.3f}σ, the largest at seed {seeds[worst]}; "
            f"{sum(d <= 0.1 for d in distances)} of {len(seeds)} within 0.1σ), per seed: "
            + ", ".join(f"{d:.3f}" for d in distances) + "."]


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


def arm(tmp: Path) -> tuple[list[str], list[str], list[str], dict[str, float]]:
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
    size_lines += ["", "Where the image's code goes (`arm-none-eabi-nm --size-sort -S`, code "
                   "symbols):", ""] + image_breakdown(image, objects + [tmp / "firmware.o"])
    loop = arm_loop_instructions(tmp / "fc_cal.o", "fc_apply_array_f32")
    size_lines += ["", f"fc_apply_array_f32 on the M4F: **{loop} instructions a sample** (its "
                   "loop, counted in the -Os disassembly; straight-line code, one branch back)."]
    state = ["| struct | bytes (Cortex-M4F) |", "|---|---|"]
    for name in STATES:
        value = read_constant(tmp / "sizes.o", f"size_{name}")
        state.append(f"| {name} | {value} |")
    states = {name: read_constant(tmp / "sizes.o", f"size_{name}") for name in STATES}
    figures = {"flash": t + d - et - ed, "ram": d + b - ed - eb, "apply_m4f": loop,
               "state": states["fc_detector"] + states["fc_poses"]}
    return size_lines, stack_lines(tmp), state, figures


#: Firmware images by configuration (fieldcal/fc_config.h macros): examples/firmware.c built
#: with the same macros, so it calls what the configuration has.
CONFIGS = [
    ("full: detector with noisier holds, coverage, closed form, refinement, apply", []),
    ("without the refinement", ["-DFC_WITH_REFINE=0"]),
    ("apply + detector + closed form (no coverage, no refinement)",
     ["-DFC_WITH_REFINE=0", "-DFC_WITH_COVERAGE=0"]),
    ("the same without noisier holds",
     ["-DFC_WITH_REFINE=0", "-DFC_WITH_COVERAGE=0", "-DFC_WITH_NOISY_HOLDS=0"]),
    ("the same, FC_MAX_POSES=14 and FC_BATCHES=1 (batch variance exact for poses under 40 "
     "blocks)",
     ["-DFC_WITH_REFINE=0", "-DFC_WITH_COVERAGE=0", "-DFC_WITH_NOISY_HOLDS=0",
      "-DFC_MAX_POSES=14", "-DFC_BATCHES=1"]),
]

#: The library's doubles as floats, for the size alone (not a supported build: the closed
#: form and the sums of offset-binary counts need double; its results were not measured).
AS_FLOAT = ("#include <math.h>\n#include <string.h>\n#define double float\n#define sqrt sqrtf\n"
            "#define fabs fabsf\n#define floor floorf\n#define ceil ceilf\n"
            "#define atan2 atan2f\n#include \"{}\"\n")


def config_image(tmp: Path, defines: list[str], as_float: bool = False) -> dict[str, object]:
    """Flash and RAM the firmware image of one configuration adds over an empty main(), its
    code by origin, and the detector's and pose store's sizes."""
    tmp.mkdir(parents=True, exist_ok=True)
    include = ["-I", str(C / "include"), "-I", str(C / "src"), "-I", str(C / "examples")]
    flags = [*ARM, *include, *defines]
    if as_float:
        flags.append("-fsingle-precision-constant")
    objects = []
    sources = [C / "src" / f"{name}.c" for name in SOURCES] + [C / "examples" / "firmware.c"]
    stub = tmp / "stub.c"
    stub.write_text('#include "fieldcal/fieldcal.h"\n#include "firmware.h"\n' + STUB)
    sizes = tmp / "sizes.c"
    sizes.write_text('#include "fieldcal/fieldcal.h"\n' + "\n".join(
        f"const unsigned size_{name} = sizeof({name});" for name in ("fc_detector", "fc_poses"))
        + "\nconst unsigned size_ring = sizeof(((fc_detector *)0)->ring);")
    for source in [*sources, stub, sizes]:
        if as_float and source.parent != tmp:
            wrapped = tmp / f"float_{source.name}"
            wrapped.write_text(AS_FLOAT.format(source))
            source = wrapped
        obj = tmp / f"{source.stem}.o"
        run([*flags, "-c", str(source), "-o", str(obj)], cwd=tmp)
        objects.append(obj)
    image = tmp / "firmware.elf"
    run([*ARM, "--specs=nano.specs", "--specs=nosys.specs", "-Wl,--gc-sections",
         *[str(o) for o in objects if o.stem != "sizes"], "-lm", "-o", str(image)])
    empty = tmp / "empty.c"
    empty.write_text("int main(void) { return 0; }\n")
    run([*ARM, "--specs=nano.specs", "--specs=nosys.specs", "-Wl,--gc-sections", str(empty),
         "-o", str(tmp / "empty.elf")])
    t, d, b = arm_size(image)
    et, ed, eb = arm_size(tmp / "empty.elf")
    groups = code_groups(image, [o for o in objects if o.stem not in ("stub", "sizes")])
    return {"flash": t + d - et - ed, "ram": d + b - ed - eb, "groups": groups,
            "detector": read_constant(tmp / "sizes.o", "size_fc_detector"),
            "poses": read_constant(tmp / "sizes.o", "size_fc_poses"),
            "ring": read_constant(tmp / "sizes.o", "size_ring")}


def config_lines(tmp: Path) -> tuple[list[str], dict[str, float]]:
    """The configurations' table, and the smallest fit configuration's figures for the aims."""
    lines = ["| configuration | flash over empty main (B) | fieldcal code | libgcc soft double | "
             "newlib, libm | static RAM (B) | fc_detector + fc_poses (B) |",
             "|---|---|---|---|---|---|---|"]
    figures: dict[str, float] = {}
    rows = [(text, defines, False) for text, defines in CONFIGS]
    rows.append(("the same, every double of the library compiled as float (size only: not a "
                 "supported build)", CONFIGS[-1][1], True))
    for i, (text, defines, as_float) in enumerate(rows):
        found = config_image(tmp / f"config{i}", defines, as_float)
        groups = found["groups"]
        lines.append(f"| {text} | {found['flash']} | {groups.get('fieldcal', 0)} | "
                     f"{groups.get('libgcc software double', 0)} | "
                     f"{groups.get('newlib, libm, start-up', 0)} | {found['ram']} | "
                     f"{found['detector']} + {found['poses']} |")
        if i == 3:
            figures["flash_min"] = float(found["flash"])  # type: ignore[arg-type]
        if i == 4:
            figures["state_min"] = float(found["detector"]) + float(found["poses"])  # type: ignore[arg-type]
        figures[f"flash{i}"] = float(found["flash"])  # type: ignore[arg-type]
        figures[f"code{i}"] = float(groups.get("fieldcal", 0))
        figures[f"libgcc{i}"] = float(groups.get("libgcc software double", 0))
        for part in ("detector", "poses", "ring"):
            figures[f"{part}{i}"] = float(found[part])  # type: ignore[arg-type]
    lines += ["", "What each component adds (differences of the rows above): the refinement "
              f"{figures['flash0'] - figures['flash1']:.0f} B, the coverage and its advice "
              f"{figures['flash1'] - figures['flash2']:.0f} B, the noisier holds "
              f"{figures['flash2'] - figures['flash3']:.0f} B; double rather than float "
              f"{figures['flash3'] - figures['flash5']:.0f} B in the smallest configuration."]
    return lines, figures


def code_groups(image: Path, objects: list[Path]) -> dict[str, int]:
    """Code bytes of the linked image by origin (see image_breakdown)."""
    return {group: total for group, total, _ in _groups(image, objects)}


def _groups(image: Path, objects: list[Path]) -> list[tuple[str, int, str]]:
    """Code bytes of the linked image by origin: fieldcal, libgcc's software double, the rest;
    with the largest symbols of each."""
    ours = set()
    for obj in objects:
        for line in run(["arm-none-eabi-nm", "--defined-only", str(obj)]).splitlines():
            ours.add(line.split()[-1])
    groups: dict[str, int] = {}
    biggest: dict[str, list[tuple[int, str]]] = {}
    seen = set()
    for line in run(["arm-none-eabi-nm", "--size-sort", "-S", str(image)]).splitlines():
        parts = line.split()
        # libgcc names one routine twice (__aeabi_dadd and __adddf3): count an address once.
        if len(parts) != 4 or parts[2] not in "tTwW" or parts[0] in seen:
            continue
        seen.add(parts[0])
        size, name = int(parts[1], 16), parts[3]
        if name in ours:
            group = "fieldcal"
        elif re.match(r"__(aeabi_[dfl]|.*[ds]f[23]|.*df[sd]i|.*sidf|.*unsdf|fix|float|cmpdf|"
                      r"eqdf|gedf|ledf|gtdf|ltdf|nedf|unorddf)", name):
            group = "libgcc software double"
        else:
            group = "newlib, libm, start-up"
        groups[group] = groups.get(group, 0) + size
        biggest.setdefault(group, []).append((size, name))
    return [(group, total, ", ".join(f"{name} {size}" for size, name in
                                      sorted(biggest[group])[::-1][:8]))
            for group, total in sorted(groups.items(), key=lambda item: -item[1])]


def image_breakdown(image: Path, objects: list[Path]) -> list[str]:
    """Code bytes of the linked image by origin, as a table."""
    lines = ["| from | bytes | largest |", "|---|---|---|"]
    lines += [f"| {group} | {total} | {top} |" for group, total, top in _groups(image, objects)]
    return lines


def arm_loop_instructions(obj: Path, function: str) -> int:
    """Instructions one pass of the function's loop executes: from the loop's head (the target
    of the branch back) to that branch, less the exit block the head's test jumps over."""
    dump = run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(obj)])
    body = dump.split(f"<{function}>:\n", 1)[1].split("\n\n", 1)[0]
    rows = [(int(m.group(1), 16), m.group(2)) for m in
            re.finditer(r"^\s*([0-9a-f]+):\s+(.*)$", body, re.M)]
    back = [(a, int(m.group(1), 16)) for a, text in rows
            if (m := re.match(r"b(?:\.n|\.w)?\s+([0-9a-f]+)\b", text)) and int(m.group(1), 16) < a]
    end, head = min(back, key=lambda branch: branch[1])  # exits branch back to the epilogue
    test = [text for a, text in rows if a > head][0]
    entry = int(re.match(r"b[\w.]*\s+([0-9a-f]+)", test).group(1), 16)  # the loop body
    assert test.startswith("b") and entry > head, test
    return 2 + sum(1 for a, _ in rows if entry <= a <= end)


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


def callgrind(lib: Path, tmp: Path, defines: list[str]) -> tuple[str, str, dict[str, float]]:
    """callgrind_annotate's inclusive and exclusive listings of CALLGRIND_MAIN on ``lib``, and
    fc_detect.c's instructions a sample by source function (by_source)."""
    tmp.mkdir(parents=True, exist_ok=True)
    source = tmp / "cg.c"
    source.write_text(CALLGRIND_MAIN)
    binary = tmp / "cg"
    run(["cc", "-std=gnu99", "-O2", "-g", *defines, "-I", str(C / "include"), str(source),
         str(lib), "-lm", "-o", str(binary)])
    out = tmp / "callgrind.out"
    run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(binary)])
    return (run(["callgrind_annotate", "--inclusive=yes", str(out)]),
            run(["callgrind_annotate", str(out)]), by_source(out, C / "src" / "fc_detect.c"))


def by_source(out: Path, source: Path) -> dict[str, float]:
    """Instructions a sample executed on the lines of ``source``, by the function whose body
    holds the line (so an inlined helper counts as itself), from callgrind's line costs."""
    owner, current = {}, "?"
    for number, text in enumerate(source.read_text().splitlines(), 1):
        match = re.match(r"^(?:static |inline )*[\w ]+?\**\b(\w+)\(", text)
        if match and not text.endswith(";"):
            current = match.group(1)
        owner[number] = current
    names: dict[str, str] = {}
    totals: dict[str, int] = {}
    here, line, skip = "", 0, False
    for row in out.read_text().splitlines():
        named = re.match(r"^(fl|fi|fe|cfi|cfl)=\((\d+)\)(?: (.*))?$", row)
        if named:
            if named.group(3):
                names[named.group(2)] = named.group(3)
            if named.group(1) in ("fl", "fi", "fe"):
                here = names[named.group(2)]
            continue
        if row.startswith("calls="):
            skip = True  # the next cost line is the call's inclusive cost
            continue
        cost = re.match(r"^([+-]?\d+|\*) (\d+)$", row)
        if cost:
            position = cost.group(1)
            line = line if position == "*" else (
                line + int(position) if position[0] in "+-" else int(position))
            if not skip and here.endswith(source.name):
                totals[owner.get(line, "?")] = totals.get(owner.get(line, "?"), 0) + int(
                    cost.group(2))
            skip = False
    return {name: total / 100000 for name, total in totals.items()}


def per_sample(annotated: str, name: str) -> float:
    """A function's instructions in the listing over the N = 10⁵ samples."""
    match = re.search(r"^\s*([\d,]+) .*\b" + name + r"\b", annotated, re.M)
    return int(match.group(1).replace(",", "")) / 100000 if match else 0.0


def instructions(lib: Path, quiet_lib: Path, tmp: Path) -> tuple[list[str], dict[str, float]]:
    """Instructions a sample of apply and of the detector, with and without noisier holds,
    and the detector's split over its functions (exclusive)."""
    lines = ["| function | instructions per sample (host x86-64, library -O3) |", "|---|---|"]
    figures: dict[str, float] = {}
    inclusive, _, split_full = callgrind(lib, tmp / "full", [])
    for name in ("apply_inline", "fc_apply_array_f32", "fc_detect_update"):
        label = "fc_apply_f32 (inline, in a loop)" if name == "apply_inline" else name
        figures[name] = per_sample(inclusive, name)
        lines.append(f"| {label} | {figures[name]:.1f} |")
    quiet, _, split_quiet = callgrind(quiet_lib, tmp / "quiet", ["-DFC_WITH_NOISY_HOLDS=0"])
    figures["detect_quiet"] = per_sample(quiet, "fc_detect_update")
    lines.append(f"| fc_detect_update, FC_WITH_NOISY_HOLDS=0 | {figures['detect_quiet']:.1f} |")
    for label, split in (("with noisier holds", split_full), ("without", split_quiet)):
        shown = ", ".join(f"{name} {value:.1f}" for name, value in
                          sorted(split.items(), key=lambda item: -item[1]) if value >= 0.5)
        lines.append(f"\nThe detector's instructions a sample by source function ({label}; "
                     f"an inlined helper counted as itself; 0.5 and more): {shown}.")
    figures["per_sample"] = split_full.get("fc_detect_update", 0.0)
    figures["block_work"] = figures["fc_detect_update"] - figures["per_sample"]
    figures["block_work_quiet"] = figures["detect_quiet"] - split_quiet.get("fc_detect_update",
                                                                             0.0)
    return lines, figures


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


#: The first round's figures (bench/results/clib.md at b733d12): flash and RAM the firmware
#: image adds, the detector's and pose store's state, instructions a sample.
FIRST_ROUND = {"flash": 26940, "ram": 2236, "state": 2180, "apply_inline": 51.0,
               "fc_apply_array_f32": 50.0, "fc_detect_update": 219.4}

#: The previous round's figures (bench/results/clib.md at c7bf221), before issue 21's cost
#: pass.
PREVIOUS_ROUND = {"flash": 30364, "flash_min": 18312, "state": 2916, "state_min": 1636,
                  "apply_m4f": 28, "fc_apply_array_f32": 40.0, "fc_detect_update": 171.5,
                  "detect_quiet": 149.8}

#: Each aim of issue 21: the figure, its aim, and what stands between them where it is missed
#: (str.format fields: the figures measured in this run).
AIMS = [
    ("all code ≤ 8 KB flash: the full library (the linked image, over an empty main)", "flash",
     8192, "B",
     "the full image holds five components; the per-configuration table gives what each adds "
     "(the coverage {cover:.0f} B, the refinement {refine:.0f} B, the noisier holds "
     "{noisy:.0f} B)"),
    ("all code ≤ 8 KB flash: apply + detector + closed form, no noisier holds (the smallest "
     "configuration that fits)", "flash_min", 8192, "B",
     "in double the detector, the Li–Griffiths solve and its 6 × 6 and 3 × 3 eigenproblems "
     "are software-double calls on the M4F (single precision only): fieldcal's code alone is "
     "{code3:.0f} B, and libgcc's double routines add {libgcc3:.0f} B. The same source with "
     "every double as float (last row of the table) is still {flash5:.0f} B, and would lose "
     "what the equality tests need (offset-binary counts' sums, the closed form to 1e-5)"),
    ("fit state ≤ 1 KB RAM: full library (detector + 32-pose store)", "state", 1024, "B",
     "the detector is {detector0:.0f} B: its ring of FC_DETECT_RING blocks {ring0:.0f} B, the "
     "pose's batch sums (FC_BATCHES = 6) 200 B, the noisier holds' sums and their own batch "
     "sums {holds:.0f} B; the pose store is 40 B a pose ({poses0:.0f} B for 32)"),
    ("fit state ≤ 1 KB RAM: no noisier holds, FC_MAX_POSES=14, FC_BATCHES=1", "state_min",
     1024, "B",
     "the ring alone is {ring4:.0f} B (11 blocks, the centred window: a block's time span, "
     "mean, scatter and gyro mean in float, 44 B) and 14 poses are {poses4:.0f} B, together "
     "over 1 KB before any other state; the rest of the detector ({rest:.0f} B) is its "
     "settings, counters, the pose's batch sums (60 B) and 272 B in double: the block, window, "
     "gyro-level and pose sums, the first sample they are about and the still reference "
     "(float sums lose the variance of offset-binary counts)"),
    ("apply ≤ 30 instructions a sample: fc_apply_array_f32 on the M4F", "apply_m4f", 30,
     "", ""),
    ("apply ≤ 30 instructions a sample: fc_apply_array_f32, x86-64 callgrind",
     "fc_apply_array_f32", 30, "",
     "a sample is 3 loads, 3 subtractions, 9 products, 6 sums and 3 stores (24), and x86-64's "
     "SSE arithmetic is two-operand, so 6 of the products first copy a register: 30 before "
     "the finiteness test and the loop. Vectorising across lanes (M's columns as 4-float "
     "arrays) gives 25 at -O2 but 32 at -O3 and an inner loop at -Os (the M4F build), and FMA "
     "would change the float32 rounding that equality with Python needs; the M4F's "
     "three-operand VFP does the loop in {apply_m4f:.0f}"),
    ("accumulate + detect ≤ 100 instructions a sample, x86-64 callgrind (with noisier holds)",
     "fc_detect_update", 100, "",
     "the split by source function above: the per-sample part alone is {per_sample:.0f} "
     "(7 floats converted to double, 3 subtractions of the first sample, 3 squares, 9 "
     "double sums, a 7-term finiteness test, the block count), and the block work, once per "
     "10 samples, {block_work:.0f} a sample: the block's means and scatters, the window's "
     "slide and its sums afresh each window length (rounding), the χ² and gyro tests, the "
     "pose's, noisier hold's and batch sums Python's equality needs. With the per-sample part "
     "as it is, the block work would have to fall from {block_work:.0f} to {block_left:.0f} a "
     "sample"),
    ("accumulate + detect ≤ 100 instructions a sample, x86-64 callgrind (FC_WITH_NOISY_HOLDS=0)",
     "detect_quiet", 100, "",
     "as above, less the noisier holds' segment and batch sums: block work "
     "{block_work_quiet:.0f} a sample"),
]


def aims(figures: dict[str, float]) -> list[str]:
    """The aims table: first round, previous round, now, and why where an aim is missed."""
    derived = dict(figures)
    if "flash0" in figures:
        derived.update(refine=figures["flash0"] - figures["flash1"],
                       cover=figures["flash1"] - figures["flash2"],
                       noisy=figures["flash2"] - figures["flash3"],
                       holds=figures["detector0"] - figures["detector3"],
                       rest=figures["detector4"] - figures["ring4"])
    if "per_sample" in figures:
        derived.update(block_left=100.0 - figures["per_sample"])
    lines = ["| aim | first round (b733d12) | previous round (c7bf221) | now | |",
             "|---|---|---|---|---|"]
    for text, key, limit, unit, why in AIMS:
        if key not in figures:
            continue
        now = figures[key]
        verdict = "met" if now <= limit else "missed: " + why.format(**derived)
        before = f"{FIRST_ROUND[key]:g} {unit}" if key in FIRST_ROUND else "not measured"
        lines.append(f"| {text} | {before} | {PREVIOUS_ROUND[key]:g} {unit} | {now:.5g} {unit} "
                     f"| {verdict} |")
    return lines


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--fuzz":
        fuzz(int(sys.argv[2]))
        return
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        debug_info = "-DCMAKE_C_FLAGS_RELEASE=-O3 -DNDEBUG -g"  # -g: line costs, same code
        release = build(tmp / "release", "Release", debug_info)
        quiet = build(tmp / "quiet", "Release", "-DFC_WITH_NOISY_HOLDS=OFF", debug_info)
        small = build(tmp / "small", "MinSizeRel")
        report = ["# fieldcal-c: equality with Python, size, memory, instructions",
                  "", f"`python3 bench/clib.py` at {git_commit()}, "
                  f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC.", "",
                  "## Equality with Python (fit_csv on simulated classes)", "",
                  "Closed form against `normfit.closed_form` on the same pose means (the "
                  "noisier holds, weighted by their own noise, in brackets), and the "
                  "C closed form's and C refined result's distances from Python's refined result "
                  "in that result's 1σ (worst parameter), and the ratio of the 1σ.", ""]
        report += equality(release / "fit_csv", tmp)
        report += [""] + uneven_seeds(release / "fit_csv", tmp)
        report += ["", "## Code size, host (x86-64, -Os, `size libfieldcal.a`)", ""]
        report += host_sizes(small / "libfieldcal.a")
        if shutil.which("arm-none-eabi-gcc"):
            arm_dir = tmp / "arm"
            arm_dir.mkdir()
            sizes, stacks, states, figures = arm(arm_dir)
            report += ["", "## Cortex-M4F (arm-none-eabi-gcc -Os, newlib-nano)", ""] + sizes
            report += ["", "## Stack", ""] + stacks
            report += ["", "## State (caller-owned structs)", ""] + states
            lines, counted = config_lines(tmp / "configs")
            figures.update(counted)
            report += ["", "## Per configuration (Cortex-M4F -Os, newlib-nano, linked "
                       "examples/firmware.c built with the same macros)", ""] + lines
        else:
            report += ["", "arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi "
                       "libnewlib-arm-none-eabi): no Cortex-M4F figures."]
        if shutil.which("valgrind"):
            lines, counted = instructions(release / "libfieldcal.a", quiet / "libfieldcal.a",
                                          tmp / "callgrind")
            report += ["", "## Instructions per sample", ""] + lines
            figures.update(counted)
        report += ["", "## Against the aims", ""] + aims(figures)
    RESULTS.write_text("\n".join(report) + "\n")
    print(RESULTS.read_text())


if __name__ == "__main__":
    main()
