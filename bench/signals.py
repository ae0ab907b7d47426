"""Signals at every moment of a run: SIGTERM during a large CSV parse, SIGINT at start-up.

Each trial is one ``fieldcal calibrate BIG.csv -o out.json --overwrite -q`` process, over an
earlier ``out.json``, with one signal sent after a random delay:

- SIGTERM at a delay drawn uniformly over the whole run (start-up, imports, pyarrow's parse
  of the ≥ 8 MiB log, the fit, writing, exit);
- SIGINT at a delay drawn uniformly in 0-0.3 s after the process was spawned (start-up).

A trial passes when the run exits 2 with one line, ``error: interrupted (SIG...)...``, no
traceback, no temporary file left, and ``out.json`` is the earlier file byte for byte, or the
complete new one when the line says so ("after writing"). A signal is lost when the run goes
on and exits otherwise (0: it replaced its output). A process that ended before the signal
was sent is not a trial.

    python bench/signals.py [--sigterm 500] [--sigint 100] [--src SRC] [--seed S]

``--src`` runs another source tree (before/after comparisons). Results: bench/results/signals.md.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _common import HERE, git_commit

ROOT = HERE.parent


def command(src: Path) -> list[str]:
    """How to start the command of ``src``: python -m fieldcal, or (a tree from before it had
    __main__) the console entry of fieldcal.cli."""
    if (src / "fieldcal" / "__main__.py").exists():
        return [sys.executable, "-m", "fieldcal"]
    return [sys.executable, "-c", "from fieldcal.__main__ import main; main()"]


def make_log(folder: Path, src: Path) -> Path:
    """A simulated 400 Hz log of 14 poses, about 13 MB: read by pyarrow (≥ 8 MiB)."""
    log = folder / "big.csv"
    env = {**os.environ, "PYTHONPATH": str(src)}
    subprocess.run([*command(src), "simulate", "-o", str(log), "--truth",
                    str(folder / "truth.json"), "--rate", "400", "--hold", "25", "--seed", "3"],
                   check=True, env=env, capture_output=True)
    assert log.stat().st_size >= 8 << 20
    return log


def handles_sigterm(pid: int) -> bool:
    """Whether process ``pid`` has a handler of its own for SIGTERM (Linux: SigCgt in
    /proc/PID/status): fieldcal's, installed by its first lines; Python sets none."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            caught = next(line for line in status if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


def has_memory(pid: int) -> bool:
    """Whether process ``pid`` still has its address space (VmRSS in /proc/PID/status)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            return any(line.startswith("VmRSS:") for line in status)
    except OSError:
        return False


def _default_sigint() -> None:
    """In the child: SIGINT as a terminal gives it. A shell's background job (this bench run
    with &) starts with SIGINT ignored, which Python and fieldcal then keep ignoring."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def trial(argv: list[str], env: dict[str, str], signum: int, delay_s: float,
          folder: Path, old: bytes) -> dict[str, object]:
    """One run, one signal after ``delay_s``; what came of it."""
    out = folder / "out.json"
    out.write_bytes(old)
    started = time.monotonic()
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                               cwd=folder, text=True, preexec_fn=_default_sigint)
    time.sleep(max(0.0, delay_s - (time.monotonic() - started)))
    # Read before the signal: a handler installed in between only makes the trial stricter.
    ours = handles_sigterm(process.pid)
    sent = process.poll() is None
    exiting = False
    if sent:
        process.send_signal(signum)
        # Its memory already released: the process was in its exit (after os._exit), where
        # no code runs and no signal can change the status.
        exiting = not has_memory(process.pid)
    stdout, stderr = process.communicate(timeout=120)
    lines = stderr.splitlines()
    leftovers = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
    for name in leftovers:
        (folder / name).unlink()
    content = out.read_bytes() if out.exists() else None
    if content == old:
        state = "old"
    else:
        try:
            state = "new" if json.loads(content or b"").get("fieldcal") == 1 else "other"
        except ValueError:
            state = "other"
    name = signal.Signals(signum).name
    one_line = len(lines) == 1 and lines[0].startswith(f"error: interrupted ({name})")
    after = one_line and "after writing" in lines[0]
    passed = (process.returncode == 2 and one_line and "Traceback" not in stderr
              and not leftovers and state == ("new" if after else "old"))
    # Before fieldcal's first line (its handlers not yet installed): the interpreter's own
    # start-up (site, runpy), where a signal meets Python's default handling.
    early = sent and not ours
    # Lost: the run went on as if no signal had come (exit 0, 3 or 4; the output replaced).
    lost = (sent and not exiting and process.returncode >= 0
            and process.returncode not in (1, 2))
    return dict(sent=sent, delay_s=delay_s, code=process.returncode, state=state, after=after,
                passed=passed, lost=lost, early=early, exiting=exiting and not passed,
                stderr=stderr.strip()[-300:], stdout=stdout.strip()[-100:])


def phases(argv: list[str], env: dict[str, str], folder: Path, log: Path) -> dict[str, float]:
    """Median wall times of the run and of its start-up alone (the --version of the same
    command), seconds: what the random delays spread over."""
    def timed(args: list[str]) -> float:
        start = time.monotonic()
        subprocess.run(args, env=env, cwd=folder, capture_output=True, check=False)
        return time.monotonic() - start

    run_s = statistics.median(timed([*argv]) for _ in range(3))
    bare_s = statistics.median(timed([sys.executable, "-c", "pass"]) for _ in range(5))
    startup_s = statistics.median(timed([*argv[:argv.index("calibrate")], "--version"])
                                  for _ in range(3))
    return {"run_s": run_s, "startup_s": startup_s, "bare_s": bare_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sigterm", type=int, default=500)
    parser.add_argument("--sigint", type=int, default=100)
    parser.add_argument("--src", type=Path, default=ROOT / "src")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "signals.md")
    args = parser.parse_args()
    src = args.src.resolve()
    env = {**os.environ, "PYTHONPATH": str(src)}
    rng = np.random.default_rng(args.seed)
    # What an installed wheel has: byte-compiled modules (else each start-up compiles them,
    # and the start-up before the handlers is several times longer).
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True,
                   capture_output=True)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        log = make_log(folder, src)
        argv = [*command(src), "calibrate", str(log), "-o", "out.json", "--overwrite", "-q"]
        if not (src / "fieldcal" / "__main__.py").exists():
            argv.remove("--overwrite")  # a tree from before the one rule replaced its own file
        subprocess.run(argv, env=env, cwd=folder, check=True, capture_output=True)
        old = (folder / "out.json").read_bytes()
        timing = phases(argv, env, folder, log)
        results: dict[str, list[dict[str, object]]] = {"SIGTERM": [], "SIGINT": []}
        plan = ([(signal.SIGTERM, float(d)) for d in rng.uniform(0, timing["run_s"],
                                                                  args.sigterm)]
                + [(signal.SIGINT, float(d)) for d in rng.uniform(0, 0.3, args.sigint)])
        for number, index in enumerate(rng.permutation(len(plan))):
            signum, delay = plan[index]
            done = trial(argv, env, signum, delay, folder, old)
            results[signal.Signals(signum).name].append(done)
            if not done["passed"] and done["sent"]:
                print(f"  {signal.Signals(signum).name} at {delay:.3f} s: exit {done['code']}, "
                      f"{done['state']}: {done['stderr']!r}", file=sys.stderr)
            if number % 50 == 49:
                print(f"{number + 1} of {len(plan)} trials", file=sys.stderr)
        size = log.stat().st_size
    write(args, src, log_bytes=size, timing=timing, results=results)


def write(args: argparse.Namespace, src: Path, log_bytes: int, timing: dict[str, float],
          results: dict[str, list[dict[str, object]]]) -> None:
    lines = [
        "# Signals at every moment of a run",
        "",
        f"`python bench/signals.py --sigterm {args.sigterm} --sigint {args.sigint} --seed "
        f"{args.seed}`{' --src ' + str(args.src) if args.src != ROOT / 'src' else ''}, "
        f"commit {git_commit() or '?'}, source tree `{src}`.",
        "",
        f"Each trial: `calibrate big.csv -o out.json --overwrite -q` over an earlier out.json; "
        f"big.csv is a simulated 400 Hz log of {log_bytes / 2**20:.1f} MiB (parsed by pyarrow: "
        f"≥ 8 MiB). Median run {timing['run_s']:.2f} s, of which start-up (`--version` of the "
        f"same command) {timing['startup_s']:.2f} s. SIGTERM is sent at a delay uniform over "
        f"0-{timing['run_s']:.2f} s, SIGINT uniform over 0-0.3 s after spawn.",
        "",
        "| signal | trials (sent while running) | of them before fieldcal's handlers | passed | "
        "lost (run went on) | failed after the handlers | failed before | came during the "
        "exit | old output kept | new output, said so | exits |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, done in results.items():
        sent = [d for d in done if d["sent"]]
        passed = sum(bool(d["passed"]) for d in sent)
        lost = sum(bool(d["lost"]) for d in sent)
        codes = Counter(d["code"] for d in sent)
        early = sum(bool(d["early"]) for d in sent)
        failed = [d for d in sent if not d["passed"] and not d["exiting"]]
        late = sum(not d["early"] for d in failed)
        lines.append(
            f"| {name} | {len(sent)} (of {len(done)}) | {early} | {passed} | {lost} | {late} | "
            f"{len(failed) - late} | {sum(bool(d['exiting']) for d in sent)} | "
            f"{sum(d['state'] == 'old' for d in sent)} | "
            f"{sum(bool(d['after']) for d in sent)} | "
            f"{', '.join(f'{c}: {n}' for c, n in sorted(codes.items(), key=str))} |")
    lines += ["", "Where the SIGTERMs landed (delay as a share of the median run) and how they "
              "ended:", "", "| delay | trials | passed | lost |", "|---|---|---|---|"]
    sent = [d for d in results["SIGTERM"] if d["sent"]]
    for low in np.arange(0, 1.0, 0.1):
        bucket = [d for d in sent if low <= float(d["delay_s"]) / timing["run_s"] < low + 0.1]
        lines.append(f"| {low:.0%}-{low + 0.1:.0%} | {len(bucket)} | "
                     f"{sum(bool(d['passed']) for d in bucket)} | "
                     f"{sum(bool(d['lost']) for d in bucket)} |")
    failures = [d for name in results for d in results[name] if d["sent"] and not d["passed"]]
    early = [d for name in results for d in results[name] if d["early"]]
    if early:
        lines += ["", f"{len(early)} signals came before fieldcal's handlers were installed "
                  "(no SIGTERM handler in /proc/PID/status when the signal was sent), at most "
                  f"{1000 * max(float(d['delay_s']) for d in early):.0f} ms after spawn; the "
                  f"interpreter alone (`python -c pass`, with the venv's site) takes "
                  f"{1000 * timing['bare_s']:.0f} ms to start and end on this (shared) machine. "
                  "Until the interpreter has run `import site` and runpy (or the console "
                  "script's `import re`), no code of fieldcal can run: a signal there meets "
                  "Python's own handling (SIGTERM kills, exit -15; SIGINT raises "
                  "KeyboardInterrupt where no code can catch it, or kills, exit -2). The "
                  "earlier output is kept in every such case: nothing was written yet."]
        lines += ["", "The failures (first 10):", ""]
        lines += [f"- {float(d['delay_s']):.3f} s: exit {d['code']}, output {d['state']}, "
                  f"stderr `{str(d['stderr'])[:200]}`" for d in failures[:10]]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines) + "\n"
    if args.out.exists() and args.src != ROOT / "src":
        text = (args.out.read_text(encoding="utf-8") + "\n"
                + text.replace("# Signals", "## Before: signals", 1))
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
