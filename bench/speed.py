#!/usr/bin/env python3
"""Start-up and bounded-memory benchmark of ``fieldcal calibrate``.

    python3 bench/speed.py            # full run (~1 min on 2 cores), writes bench/results/speed.md
    python3 bench/speed.py --quick    # small repetition counts, no 1-hour log (smoke test)

Part 1 (start-up / whole-process cost): a 501 s, 100 Hz simulated log with gyro (50 100 rows) is
made with ``fieldcal simulate``; then, interleaved A,B,A,B,... as fresh processes:

  A  fieldcal calibrate LOG -o OUT.json -q
  B  python3 -c "import numpy as np; np.loadtxt('LOG', delimiter=',', skiprows=1)"

both through the PATH commands a user types (pyenv shims here) and through the resolved
executables (no shim), to separate the shim's cost. Target: median(A)/median(B) <= 1.5.
Plus ``-X importtime`` of ``import fieldcal.cli`` and of a whole ``calibrate`` run, the modules a
calibrate run leaves in ``sys.modules`` (scipy/matplotlib must be absent) and an in-process phase
breakdown.

Part 2 (bounded memory): 1 kHz logs of 6 min (360 k rows) and 1 h (3.6 M rows, ~300 MB, under
/tmp, written chunk-wise, deleted at the end) plus the 100 Hz log; peak RSS (wait4 ru_maxrss of
that very child, cross-checked with /usr/bin/time -v) and wall time of ``fieldcal calibrate``;
``np.loadtxt`` of the whole file and a bare ``import numpy`` for reference; a cProfile of the
1-hour calibrate run (top functions).

Nothing under src/ or tests/ is touched; all scratch files live in a temporary folder.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = HERE / "results" / "speed.md"

LOADTXT = "import numpy as np; np.loadtxt('{log}', delimiter=',', skiprows=1)"


# -- helpers ---------------------------------------------------------------------------------
def resolve_real(name: str) -> str:
    """The real executable behind a (pyenv) shim, else the PATH one."""
    found = shutil.which(name)
    if found is None:
        raise SystemExit(f"{name} not on PATH")
    if "/shims/" in found and shutil.which("pyenv"):
        out = subprocess.run(["pyenv", "which", name], capture_output=True, text=True)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    return found


GNU_TIME = "/usr/bin/time" if Path("/usr/bin/time").exists() else None


def run_timed(cmd: list[str]) -> tuple[float, int, str]:
    """Run ``cmd`` as a fresh process; (wall s, return code, stderr tail)."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
    return wall, proc.returncode, proc.stderr.decode(errors="replace")[-2000:]


def run_measured(cmd: list[str]) -> tuple[float, float, int, str]:
    """Run ``cmd``; (wall s, peak RSS MiB of that process, return code, stderr tail).

    The peak RSS comes from GNU time (``%M``): it forks from a tiny C process, so the child's
    high-water mark is its own. (A child spawned directly from this Python process inherits the
    parent's mm on vfork/exec and reports max(parent RSS, child RSS) in ru_maxrss.) Without
    /usr/bin/time, ``os.wait4`` of the child is used and small values are an upper bound.
    """
    if GNU_TIME:
        with tempfile.NamedTemporaryFile("r", suffix=".time") as rec:
            t0 = time.perf_counter()
            proc = subprocess.run([GNU_TIME, "-f", "%M", "-o", rec.name, *cmd],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            wall = time.perf_counter() - t0
            text = Path(rec.name).read_text().strip().splitlines()
        kib = float(text[-1]) if text and text[-1].isdigit() else float("nan")
        return wall, kib / 1024.0, proc.returncode, proc.stderr.decode(errors="replace")[-2000:]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert child.stderr is not None
    err = child.stderr.read()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t0
    child.returncode = os.waitstatus_to_exitcode(status)
    child.stderr.close()
    return wall, usage.ru_maxrss / 1024.0, child.returncode, err.decode(errors="replace")[-2000:]


def check(result: tuple[float, float, int, str], what: str) -> tuple[float, float, int, str]:
    if result[2] != 0:
        raise SystemExit(f"{what} failed (exit {result[2]}):\n{result[3]}")
    return result


def chunk_rows() -> int | str:
    try:
        from fieldcal.io.csv import CHUNK_ROWS
    except ImportError:
        return "?"
    return CHUNK_ROWS


def md_table(header: list[str], rows: list[list[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def fmt_ms(seconds: float) -> str:
    return f"{1000 * seconds:.0f}"


def rows_of(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(buf.count(b"\n") for buf in iter(lambda: f.read(1 << 20), b"")) - 1


# -- log generation --------------------------------------------------------------------------
def write_sim_log(path: Path, *, n_poses: int, hold_s: float, rate_hz: float, seed: int,
                  chunk_rows: int = 200_000) -> tuple[int, float]:
    """Simulate once (SimConfig) and write the canonical CSV chunk-wise; (rows, seconds)."""
    import numpy as np

    from fieldcal import simulate as sim

    t0 = time.perf_counter()
    config = sim.SimConfig(poses="random", n_poses=n_poses, hold_s=hold_s, rate_hz=rate_hz)
    result = sim.simulate(config, np.random.default_rng(seed))
    n = len(result.t_s)
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write("t,ax,ay,az,gx,gy,gz\n")
        for start in range(0, n, chunk_rows):
            stop = min(n, start + chunk_rows)
            block = np.column_stack([result.t_s[start:stop], result.accel_raw[start:stop],
                                     result.gyro_raw[start:stop]])
            np.savetxt(f, block, fmt="%.9g", delimiter=",")
    del result
    return n, time.perf_counter() - t0


# -- in-process probes (run as fresh subprocesses of this script) -----------------------------
def probe_modules(log: str, out: str) -> None:
    """Print the modules left in sys.modules by one in-process ``calibrate`` (fieldcal.cli.run)."""
    before = set(sys.modules)
    import fieldcal.cli

    rc = fieldcal.cli.run(["calibrate", log, "-o", out, "-q"])
    after = sorted(set(sys.modules))
    sys.stdout.write(f"rc {rc}\nbaseline {len(before)}\n" + "\n".join(after) + "\n")


def probe_phases(log: str, out: str) -> None:
    """Time the phases of ``fieldcal calibrate`` in one cold process (mirrors cli.calibrate)."""
    marks: list[tuple[str, float]] = []
    t = time.perf_counter()

    def mark(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        marks.append((name, now - t))
        t = now

    import math

    import fieldcal.cli  # noqa: F401
    mark("import fieldcal.cli (click)")
    from fieldcal import normfit, pipeline, report, static  # noqa: F401
    from fieldcal.calibration import (
        Calibration,
        calfile,  # noqa: F401
    )
    from fieldcal.io.csv import read
    from fieldcal.recording import Recording
    mark("import numpy + fieldcal core + calfile")
    settings = static.DetectorSettings(gyro_gate_rad_s=math.radians(0.5))
    recording = read(Path(log))
    chunks = list(recording.chunks())
    mark(f"read + parse CSV ({len(chunks)} chunk(s), recording.chunks())")
    parsed = Recording(source=recording.source, triads=recording.triads,
                       time=recording.time, _read=lambda rows: iter(chunks))
    reduced = pipeline.reduce(parsed, settings)
    mark("reduce to blocks (BlockAccumulator)")
    detection = pipeline.detect(reduced, settings)
    run = pipeline.analyse_accel(reduced, detection, gravity=9.80665, settings=settings)
    mark(f"detect + coverage ({len(run.poses)} poses)")
    run = pipeline.fit_accel(run)
    mark("pipeline.fit_accel (fits + robust loop + final LOO)")
    cal = Calibration(sensors={"accel": pipeline.accel_result(run)}, source=Path(log).name)
    mark("pipeline.accel_result")
    cal.save(Path(out))
    mark("Calibration.save (+ schema validation, atomic write)")
    # Cost of the leave-one-out cross-validation alone, on the final poses.
    import numpy as np
    means = np.array([p.mean for p in run.poses])
    noise = np.array([run.noise_per_sample / p.n for p in run.poses])
    t1 = time.perf_counter()
    normfit.fit(means, noise, run.gravity, kind=run.kind, cross_validate=False)
    t2 = time.perf_counter()
    normfit.fit(means, noise, run.gravity, kind=run.kind, cross_validate=True)
    t3 = time.perf_counter()
    for name, seconds in marks:
        print(f"{seconds:.6f}\t{name}")
    print(f"{t2 - t1:.6f}\t(extra) one normfit.fit, cross_validate=False")
    print(f"{t3 - t2:.6f}\t(extra) one normfit.fit, cross_validate=True")


def probe_retained(log: str) -> None:
    """Bytes of parsed CSV chunks kept alive by the block accumulator before ``finish()``.

    Mirrors pipeline.reduce (rate from the first chunk, static.block_length), feeds every
    chunk to static.BlockAccumulator and, just before ``finish()``, adds up the bytes the
    accumulated parts own and the distinct root buffers they reference (a numpy view keeps its
    whole base array alive). Prints: rows, chunks, owned bytes, referenced bytes, VmHWM kB.
    """
    import math

    import numpy as np

    from fieldcal import static
    from fieldcal.io.csv import read

    settings = static.DetectorSettings(gyro_gate_rad_s=math.radians(0.5))
    recording = read(Path(log))
    acc = None
    chunks = 0
    for chunk in recording.chunks():
        if acc is None:
            rate = 1.0 / float(np.median(np.diff(chunk.t)))
            acc = static.BlockAccumulator(static.block_length(rate, settings))
        acc.feed(chunk.t, chunk.triads["accel"],
                 {k: v for k, v in chunk.triads.items() if k != "accel"})
        chunks += 1
    assert acc is not None
    own = roots = 0
    seen: set[int] = set()
    for part in acc._parts:  # noqa: SLF001 - diagnostic only
        for value in part.values():
            own += value.nbytes
            base = value
            while isinstance(base.base, np.ndarray):
                base = base.base
            if id(base) not in seen:
                seen.add(id(base))
                roots += base.nbytes
    hwm = next(line.split()[1] for line in open("/proc/self/status")
               if line.startswith("VmHWM"))
    blocks = acc.finish()
    print(int(blocks.n.sum()), chunks, own, roots, hwm)


def probe_profile(log: str, out: str, preimport: bool = False) -> None:
    """cProfile of one in-process calibrate; top functions by internal time.

    ``preimport``: import every module the run needs first, so only run-time work is profiled
    (first-call costs such as compiling the JSON schema stay in).
    """
    import cProfile
    import io
    import pstats

    import fieldcal.cli
    if preimport:
        import fastjsonschema  # noqa: F401
        import numpy.ma  # noqa: F401

        import fieldcal.calibration.calfile  # noqa: F401
        import fieldcal.io.files  # noqa: F401
        import fieldcal.pipeline  # noqa: F401
        import fieldcal.report  # noqa: F401

    prof = cProfile.Profile()
    prof.enable()
    rc = fieldcal.cli.run(["calibrate", log, "-o", out, "-q"])
    prof.disable()
    buf = io.StringIO()
    stats = pstats.Stats(prof, stream=buf)
    stats.sort_stats("tottime").print_stats(15)
    stats.sort_stats("cumulative").print_stats(r"fieldcal|fastjsonschema", 18)
    print(f"rc {rc}")
    text = buf.getvalue().replace(str(REPO) + "/", "")
    text = re.sub(r"/\S*/site-packages/", "", text)
    print(text)


# -- part 1 ----------------------------------------------------------------------------------
def parse_importtime(stderr: str) -> list[tuple[int, int, int, str]]:
    """(self us, cumulative us, depth, name) per imported module."""
    out = []
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            out.append((int(m[1]), int(m[2]), len(m[3]) // 2, m[4]))
    return out


def importtime_tables(entries: list[tuple[int, int, int, str]], top: int) -> tuple[str, str, int]:
    top_level = [e for e in entries if e[2] == 0]
    total = sum(e[1] for e in top_level)
    by_cum = sorted(top_level, key=lambda e: -e[1])[:top]
    by_self = sorted(entries, key=lambda e: -e[0])[:top]
    t1 = md_table(["top-level import", "cumulative ms", "share"],
                  [[f"`{e[3]}`", f"{e[1] / 1000:.1f}", f"{100 * e[1] / total:.0f} %"]
                   for e in by_cum])
    t2 = md_table(["module", "self ms", "cumulative ms"],
                  [[f"`{e[3]}`", f"{e[0] / 1000:.1f}", f"{e[1] / 1000:.1f}"] for e in by_self])
    return t1, t2, total


def part1(work: Path, reps: int, py_shim: str, fc_shim: str, py_real: str, fc_real: str,
          report: list[str]) -> Path:
    log = work / "log500.csv"
    out = work / "log500.cal.json"
    t0 = time.perf_counter()
    cmd_sim = [fc_real, "simulate", "--poses", "random", "--n-poses", "30", "--hold", "14.6",
               "--rate", "100", "--seed", "1", "-o", str(log), "--truth", str(work / "truth.json")]
    subprocess.run(cmd_sim, check=True, capture_output=True)
    n_rows = rows_of(log)
    print(f"[1] simulated {log.name}: {n_rows} rows in {time.perf_counter() - t0:.1f} s",
          flush=True)

    # The narrow file: the same samples, accel columns only (t, ax, ay, az).
    narrow = work / "narrow500.csv"
    with open(log, encoding="utf-8") as source, open(narrow, "w", encoding="utf-8") as target:
        for line in source:
            target.write(",".join(line.rstrip("\n").split(",")[:4]) + "\n")
    variants = {
        "A  fieldcal calibrate (PATH/shim)": [fc_shim, "calibrate", str(log), "-o", str(out), "-q"],
        "B  python3 -c loadtxt (PATH/shim)": [py_shim, "-c", LOADTXT.format(log=log)],
        "A' fieldcal calibrate (real exe)": [fc_real, "calibrate", str(log), "-o", str(out), "-q"],
        "B' python3 -c loadtxt (real exe)": [py_real, "-c", LOADTXT.format(log=log)],
        "C  python3 -c 'import numpy' (real)": [py_real, "-c", "import numpy"],
        "D  python3 -c pass (real)": [py_real, "-c", "pass"],
        "N  fieldcal calibrate, narrow (real)": [fc_real, "calibrate", str(narrow), "-o",
                                                 str(out), "-q"],
        "M  python3 -c loadtxt, narrow (real)": [py_real, "-c", LOADTXT.format(log=narrow)],
    }
    # Warm the page cache and check every command works once; peak RSS from GNU time runs.
    rss: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(3):
        for name, cmd in variants.items():
            if out.exists():
                out.unlink()
            rss[name].append(check(run_measured(cmd), name)[1])
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(reps):
        for name, cmd in variants.items():  # interleaved: A,B,A',B',C,D,N,M, A,B,...
            if out.exists():
                out.unlink()  # every calibrate writes a fresh file (no re-read of an old one)
            wall, rc, err = run_timed(cmd)
            if rc != 0:
                raise SystemExit(f"{name} failed (exit {rc}):\n{err}")
            times[name].append(wall)
    print("[1] interleaved timing done", flush=True)

    med = {k: statistics.median(v) for k, v in times.items()}
    rows = [[f"`{k}`", len(times[k]), fmt_ms(med[k]), fmt_ms(min(times[k])),
             fmt_ms(max(times[k])), f"{statistics.median(rss[k]):.0f}"] for k in variants]
    names = list(variants)

    def ratio_row(a: str, b: str, label: str) -> list[object]:
        pair = [x / y for x, y in zip(times[a], times[b], strict=True)]
        r_med = med[a] / med[b]
        return [label, f"{r_med:.2f}", f"{min(times[a]) / min(times[b]):.2f}",
                f"{min(pair):.2f}", f"{statistics.median(pair):.2f}",
                "yes" if r_med <= 1.5 else "**no**"]

    ratios = [ratio_row(names[0], names[1], "A / B (PATH commands, as typed)"),
              ratio_row(names[2], names[3], "A' / B' (real executables)"),
              ratio_row(names[6], names[7], "N / M (narrow file t,ax,ay,az; real)")]
    report += [
        "## 1. Start-up / whole-process cost (500 s, 100 Hz log)",
        "",
        f"Log: `fieldcal simulate --poses random --n-poses 30 --hold 14.6 --rate 100 --seed 1` "
        f"-> {n_rows} rows (t, ax, ay, az, gx, gy, gz), {log.stat().st_size / 1e6:.2f} MB, "
        f"501 s. ({reps} interleaved rounds A,B,A',B',C,D,N,M of plain fresh processes, after 3 "
        "warm-up rounds under GNU time that give the peak RSS column; the output file is "
        "deleted before every calibrate so each writes a fresh one.)",
        "",
        "Commands:",
        "",
        "```",
        f"A : fieldcal calibrate LOG -o OUT.json -q                 # {fc_shim}",
        f"B : python3 -c \"{LOADTXT.format(log='LOG')}\"   # {py_shim}",
        f"A': {fc_real} calibrate LOG -o OUT.json -q",
        f"B': {py_real} -c \"{LOADTXT.format(log='LOG')}\"",
        f"C : {py_real} -c 'import numpy'",
        f"D : {py_real} -c pass",
        "N : the same as A' on NARROW, the log's t, ax, ay, az columns only",
        "M : the same as B' on NARROW",
        "```",
        "",
        md_table(["command", "n", "median ms", "min ms", "max ms", "peak RSS MiB"], rows),
        "",
        md_table(["ratio", "ratio of medians", "ratio of minima", "min pairwise ratio",
                  "median pairwise ratio", "<= 1.5 ?"], ratios),
        "",
        f"Derived (real executables, medians): interpreter alone {fmt_ms(med[names[5]])} ms, "
        f"+ numpy import {fmt_ms(med[names[4]] - med[names[5]])} ms, + loadtxt of the log "
        f"{fmt_ms(med[names[3]] - med[names[4]])} ms; fieldcal calibrate costs "
        f"{fmt_ms(med[names[2]] - med[names[4]])} ms beyond `import numpy` and "
        f"{fmt_ms(med[names[2]] - med[names[3]])} ms beyond B'. The pyenv shim adds "
        f"{fmt_ms(med[names[0]] - med[names[2]])} ms to A and "
        f"{fmt_ms(med[names[1]] - med[names[3]])} ms to B.",
        "",
    ]

    # -- import time
    it_cli = subprocess.run([py_real, "-X", "importtime", "-c", "import fieldcal.cli"],
                            capture_output=True, text=True, check=True)
    e_cli = parse_importtime(it_cli.stderr)
    t_cum, t_self, total = importtime_tables(e_cli, 10)
    cli_own = next((e[1] for e in e_cli if e[3] == "fieldcal.cli" and e[2] == 0), 0)
    report += [
        "### `python3 -X importtime -c \"import fieldcal.cli\"`",
        "",
        f"Total of top-level imports {total / 1000:.1f} ms, of which `fieldcal.cli` itself "
        f"{cli_own / 1000:.1f} ms (the rest is `site`, i.e. interpreter start-up incl. .pth "
        "files). numpy is not imported by `fieldcal.cli`: "
        f"{'numpy' not in {e[3] for e in e_cli}}.",
        "",
        t_cum, "", t_self, "",
    ]
    if out.exists():
        out.unlink()
    it_cal = subprocess.run([py_real, "-X", "importtime", fc_real, "calibrate", str(log), "-o",
                             str(out), "-q"], capture_output=True, text=True, check=True)
    e_cal = parse_importtime(it_cal.stderr)
    t_cum, t_self, total = importtime_tables(e_cal, 12)
    report += [
        f"### `python3 -X importtime {fc_real} calibrate LOG -o OUT.json -q`",
        "",
        f"Total of top-level imports {total / 1000:.1f} ms ({len(e_cal)} modules imported).",
        "",
        t_cum, "", t_self, "",
    ]

    # -- modules on the hot path (in-process, through fieldcal.cli.run)
    if out.exists():
        out.unlink()
    mods = subprocess.run([py_real, str(Path(__file__).resolve()), "--probe-modules", str(log),
                           str(out)], capture_output=True, text=True, check=True).stdout.split()
    rc = mods[1]
    names_ = mods[4:]
    top = sorted({m.split(".")[0] for m in names_})
    third = [m for m in top if m not in sys.stdlib_module_names and not m.startswith("_")
             and m not in ("__main__", "sitecustomize", "usercustomize")]
    heavy = [m for m in ("scipy", "matplotlib", "pandas", "numba", "sympy", "numpy.ma",
                         "numpy.random", "numpy.polynomial", "numpy.fft")
             if m in names_]
    sizes = {p: sum(1 for m in names_ if m == p or m.startswith(p + ".")) for p in third}
    report += [
        "### Modules a `calibrate` run imports (sys.modules after `fieldcal.cli.run([...])`)",
        "",
        f"Exit status {rc}; {len(names_)} modules in sys.modules at the end. Non-stdlib "
        "top-level packages (number of modules): "
        + ", ".join(f"`{p}` ({sizes[p]})" for p in third) + ".",
        "",
        f"- scipy imported: **{'scipy' in top}**; matplotlib imported: **{'matplotlib' in top}**;"
        f" pandas imported: **{'pandas' in top}**.",
        f"- numpy sub-packages worth noting that are loaded: "
        f"{', '.join(f'`{m}`' for m in heavy) or 'none'}.",
        "- fieldcal modules: " + ", ".join(f"`{m}`" for m in names_ if m.startswith("fieldcal"))
        + ".",
        "",
    ]

    # -- phase breakdown
    if out.exists():
        out.unlink()
    phases = subprocess.run([py_real, str(Path(__file__).resolve()), "--probe-phases", str(log),
                             str(out)], capture_output=True, text=True)
    if phases.returncode == 0:
        prow = []
        for line in phases.stdout.strip().splitlines():
            secs, name = line.split("\t", 1)
            prow.append([name, f"{1000 * float(secs):.1f}"])
        report += ["### Phase breakdown of one cold in-process calibrate (same log)", "",
                   md_table(["phase", "ms"], prow), ""]
    else:
        report += ["### Phase breakdown", "", "failed:", "```", phases.stderr[-1500:], "```", ""]
    if out.exists():
        out.unlink()
    prof = subprocess.run([py_real, str(Path(__file__).resolve()), "--probe-profile-warm",
                           str(log), str(out)], capture_output=True, text=True)
    report += ["### cProfile of the same calibrate, modules pre-imported (run-time work only)",
               "", "```", (prof.stdout.strip() or prof.stderr[-2000:]), "```", ""]
    print("[1] import analysis done", flush=True)
    return log


# -- part 2 ----------------------------------------------------------------------------------
def part2(work: Path, log100: Path, py_real: str, fc_real: str, quick: bool, reps: int,
          report: list[str]) -> None:
    big_dir = Path(tempfile.mkdtemp(prefix="fieldcal-bench-big-", dir="/tmp"))
    logs: list[tuple[str, Path, str]] = [("500 s @ 100 Hz", log100, "fieldcal simulate (CLI)")]
    gen_rows = []
    try:
        specs = [("6 min @ 1 kHz", "log6min_1khz.csv", 20, 15.85)]
        if not quick:
            specs.append(("1 h @ 1 kHz", "log1h_1khz.csv", 100, 33.97))
        for label, name, n_poses, hold in specs:
            path = big_dir / name
            gen = subprocess.run([py_real, str(Path(__file__).resolve()), "--probe-write",
                                  str(path), str(n_poses), str(hold), "1000", "7"],
                                 capture_output=True, text=True, check=True)
            n, secs = int(gen.stdout.split()[0]), float(gen.stdout.split()[1])
            gen_rows.append([label, n, f"{path.stat().st_size / 1e6:.0f}", f"{secs:.1f}",
                             f"SimConfig(poses='random', n_poses={n_poses}, hold_s={hold}, "
                             "rate_hz=1000)"])
            logs.append((label, path, "SimConfig + np.savetxt in 200 k-row chunks"))
            print(f"[2] wrote {path} ({n} rows) in {secs:.1f} s", flush=True)

        table = []
        errors = []
        for label, path, _ in logs:
            n = rows_of(path)
            mb = path.stat().st_size / 1e6
            out = work / (path.stem + ".cal.json")
            walls, peaks = [], []
            k = 1 if (quick or n > 1_000_000) else reps
            for _ in range(k):
                if out.exists():
                    out.unlink()
                wall, peak, rc, err = run_measured([fc_real, "calibrate", str(path), "-o",
                                                    str(out), "-q"])
                if rc != 0:
                    errors.append((label, rc, err))
                    break
                walls.append(wall)
                peaks.append(peak)
            lw, lp, lrc, lerr = run_measured([py_real, "-c", LOADTXT.format(log=path)])
            if walls:
                table.append([label, f"{n:,}", f"{mb:.1f}", f"{statistics.median(walls):.2f}",
                              f"{max(peaks):.0f}", f"{n / statistics.median(walls) / 1e6:.2f}",
                              f"{lw:.2f}" if lrc == 0 else f"exit {lrc}",
                              f"{lp:.0f}" if lrc == 0 else "-"])
            print(f"[2] measured {label}", flush=True)
        bare = [run_measured([py_real, "-c", "import numpy"])[1] for _ in range(3)]
        bare_py = [run_measured([py_real, "-c", "pass"])[1] for _ in range(3)]
        bare_cli = [run_measured([py_real, "-c", "import fieldcal.cli, fieldcal.pipeline"])[1]
                    for _ in range(3)]

        # Cross-check the per-child RSS with GNU time on the largest log.
        gnu = ""
        if Path("/usr/bin/time").exists():
            label, path, _ = logs[-1]
            out = work / "gnu.cal.json"
            proc = subprocess.run(["/usr/bin/time", "-v", fc_real, "calibrate", str(path), "-o",
                                   str(out), "-q"], capture_output=True, text=True)
            m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
            w = re.search(r"Elapsed \(wall clock\) time.*: (\S+)", proc.stderr)
            if m:
                gnu = (f"Cross-check, `/usr/bin/time -v fieldcal calibrate` on the {label} log: "
                       f"Maximum resident set size {int(m[1]) / 1024:.0f} MiB, elapsed "
                       f"{w[1] if w else '?'} (exit {proc.returncode}).")

        verdict = ""
        if len(table) == 3:
            r6, r60 = float(table[1][4]), float(table[2][4])
            verdict = (f"Rows x10 (6 min -> 1 h at 1 kHz): calibrate peak RSS x{r60 / r6:.2f} "
                       f"({r6:.0f} -> {r60:.0f} MiB, +{r60 - r6:.0f} MiB); wall "
                       f"x{float(table[2][3]) / float(table[1][3]):.1f}. np.loadtxt of the "
                       f"whole file: {table[1][7]} -> {table[2][7]} MiB.")
        report += [
            "## 2. Bounded memory (1 kHz logs)",
            "",
            "Generated logs (deleted at the end):",
            "",
            md_table(["log", "rows", "file MB", "generate s", "how"], gen_rows),
            "",
            f"Measured: `{fc_real} calibrate LOG -o OUT.json -q` as a fresh process (real "
            "executable, no shim); peak RSS = GNU time `%M` of that process "
            f"({'/usr/bin/time' if GNU_TIME else 'os.wait4 ru_maxrss, no /usr/bin/time'}); "
            f"fieldcal reads {chunk_rows():,}-row chunks (fieldcal.io.csv.CHUNK_ROWS); wall "
            f"= median of {reps} runs (1 run for the 1-hour log). Reference reader: "
            "`python3 -c \"np.loadtxt(LOG, ...)\"` (whole file in memory), one run.",
            "",
            md_table(["log", "rows", "file MB", "calibrate wall s", "calibrate peak RSS MiB",
                      "M rows/s", "loadtxt wall s", "loadtxt peak RSS MiB"], table),
            "",
            f"Reference RSS: `python3 -c pass` {statistics.median(bare_py):.0f} MiB, "
            f"`python3 -c \"import numpy\"` {statistics.median(bare):.0f} MiB, "
            f"`import fieldcal.cli, fieldcal.pipeline` {statistics.median(bare_cli):.0f} MiB.",
            "",
            verdict,
            "",
        ]
        if gnu:
            report += [gnu, ""]
        if errors:
            report += ["**Failures:**", ""]
            for label, rc, err in errors:
                report += [f"- {label}: exit {rc}", "", "```", err.strip(), "```", ""]

        # What the reduced Blocks keep alive (in-process, pipeline.reduce only).
        rrows = []
        for label, path, _ in logs:
            pr = subprocess.run([py_real, str(Path(__file__).resolve()), "--probe-retained",
                                 str(path)], capture_output=True, text=True)
            if pr.returncode == 0:
                n, nb, own, roots, hwm = (int(x) for x in pr.stdout.split())
                rrows.append([label, f"{n:,}", f"{nb:,}", f"{own / 2**20:.1f}",
                              f"{roots / 2**20:.1f}", f"{int(hwm) / 1024:.0f}"])
            else:
                rrows.append([label, "failed", pr.stderr.strip().splitlines()[-1:], "", "", ""])
        report += [
            "### What the block accumulator keeps alive before `finish()` (in-process)",
            "",
            "`static.BlockAccumulator` fed every chunk of `CsvLog.chunks()`; sum of `nbytes` of "
            "the arrays in its parts vs. the distinct root buffers those arrays reference "
            "(a numpy view keeps its whole base array alive):",
            "",
            md_table(["log", "rows", "CSV chunks", "parts own MiB", "parts reference MiB",
                      "VmHWM MiB"], rrows),
            "",
        ]
        print("[2] retained-memory probe done", flush=True)

        # Profile the largest log in-process.
        label, path, _ = logs[-1]
        out = work / "prof.cal.json"
        prof = subprocess.run([py_real, str(Path(__file__).resolve()), "--probe-profile",
                               str(path), str(out)], capture_output=True, text=True)
        report += [f"### cProfile of one in-process calibrate on the {label} log", "",
                   "```", (prof.stdout.strip() or prof.stderr[-2000:]), "```", ""]
        print("[2] profile done", flush=True)
    finally:
        shutil.rmtree(big_dir, ignore_errors=True)


# -- main ------------------------------------------------------------------------------------
def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 1024 / 1024:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return f"{os.cpu_count()} cores ({cpu}){mem}, {platform.system()} {platform.release()}"


def git_state() -> str:
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--", "src"],
                               capture_output=True, text=True).stdout.split("\n")
        dirty = [d[3:] for d in dirty if d.strip()]
        return f"{head}" + (f" + uncommitted changes in {', '.join(dirty)}" if dirty else "")
    except OSError:
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few repetitions, no 1-hour log")
    ap.add_argument("--reps", type=int, default=None, help="interleaved rounds (default 20)")
    ap.add_argument("--output", type=Path, default=RESULTS)
    ap.add_argument("--probe-modules", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--probe-phases", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--probe-profile", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--probe-profile-warm", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--probe-write", nargs=5, help=argparse.SUPPRESS)
    ap.add_argument("--probe-retained", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not any(getattr(args, k) for k in vars(args) if k.startswith("probe")):
        # What an installed wheel has: byte-compiled modules (scripts/test and scripts/demo do
        # this for the editable install; without it every start-up recompiles fieldcal).
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(HERE.parent / "src")],
                       check=True)
    if args.probe_modules:
        return probe_modules(*args.probe_modules)
    if args.probe_phases:
        return probe_phases(*args.probe_phases)
    if args.probe_profile:
        return probe_profile(*args.probe_profile)
    if args.probe_profile_warm:
        return probe_profile(*args.probe_profile_warm, preimport=True)
    if args.probe_retained:
        return probe_retained(args.probe_retained)
    if args.probe_write:
        path, n_poses, hold, rate, seed = args.probe_write
        n, secs = write_sim_log(Path(path), n_poses=int(n_poses), hold_s=float(hold),
                                rate_hz=float(rate), seed=int(seed))
        print(n, secs)
        return None

    reps = args.reps or (3 if args.quick else 20)
    started = time.perf_counter()
    py_shim, fc_shim = shutil.which("python3"), shutil.which("fieldcal")
    if not fc_shim:
        raise SystemExit("the fieldcal command is not on PATH (pip install -e .)")
    py_real, fc_real = resolve_real("python3"), resolve_real("fieldcal")
    import numpy

    version = subprocess.run([fc_real, "--version"], capture_output=True, text=True).stdout
    report = [
        "# fieldcal speed and memory benchmark",
        "",
        f"- date: {_dt.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- machine: {machine()}",
        f"- python {platform.python_version()} ({py_real}), numpy {numpy.__version__}, "
        f"{version.strip()}",
        f"- source: git {git_state()}",
        f"- command: `python3 bench/speed.py{' --quick' if args.quick else ''}"
        f"{f' --reps {args.reps}' if args.reps else ''}`",
        "",
    ]
    work = Path(tempfile.mkdtemp(prefix="fieldcal-bench-"))
    try:
        log100 = part1(work, reps, py_shim, fc_shim, py_real, fc_real, report)
        part2(work, log100, py_real, fc_real, args.quick, 3, report)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    report += [f"Benchmark run time: {time.perf_counter() - started:.0f} s.", ""]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text("\n".join(report))
    print(f"wrote {args.output} ({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
