#!/usr/bin/env python3
"""The gyro's fits replayed on two source trees: how far a change moves their results.

    python3 bench/gyro_replay.py --before OLD/src [--after NEW/src] [--out FILE.md]
                                 [--tests tests/test_gyro*.py ...]

1. Record: run the tests (default: every tests/test_gyro*.py and tests/test_goldens.py) on the
   ``--before`` tree with this file as a pytest plugin, which pickles the arguments of every
   call of ``gyro.fit`` (up to 400), ``gyro.fit_g_sensitivity`` (300) and
   ``gyro.select_g_sensitivity`` (150) as the tests and the goldens make them.
2. Replay every recorded call on each tree, in a fresh process each, and keep every number
   of the results (a fit, a joint fit, a choice: their arrays, floats, counts and flags).
3. Compare: per output, the largest relative difference ``max|a − b| / max|a|`` over the
   calls; the largest move of each fitted value in units of its own 1σ (the before tree's) and
   the largest relative change of each 1σ, leaving out the noise-free fits whose 1σ is below
   the plain fit's step tolerance (1e-10 relative: their end point is defined only to that);
   the choices that differ.

``--after`` defaults to this checkout's src. Writes bench/results/gyro_replay.md (or ``--out``).
Scratch files live in a temporary folder.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import datetime as dt
import functools
import itertools
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
RESULTS = HERE / "results" / "gyro_replay.md"
#: Calls recorded per function: enough of every kind, a bounded folder.
CAP = {"fit": 400, "fit_g_sensitivity": 300, "select_g_sensitivity": 150}
#: Each fitted value and its own 1σ, as the result types name them.
SIGMA_OF = {"correction": "correction_covariance", "scale": "scale_sigma",
            "misalignment": "misalignment_sigma", "matrix": "sigma", "offset": "bias_sigma"}
SIGMAS = ("scale_sigma", "misalignment_sigma", "sigma", "bias_sigma")


# -- 1. the recording plugin (active only when GYRO_REPLAY_RECORD names a folder) --------------
def pytest_configure(config: object) -> None:
    """Wrap the three fits so that every call's arguments are pickled first."""
    folder = os.environ.get("GYRO_REPLAY_RECORD")
    if not folder:
        return
    from fieldcal import gyro  # noqa: PLC0415
    from fieldcal.gyro import choice, gsens, motions  # noqa: PLC0415

    count, seen = itertools.count(), dict.fromkeys(CAP, 0)

    def recorded(name: str, inner: Any) -> Any:
        @functools.wraps(inner)
        def call(*args: Any, **kwargs: Any) -> Any:
            if seen[name] < CAP[name]:
                seen[name] += 1
                path = Path(folder) / f"{name}-{os.getpid()}-{next(count):05d}.pkl"
                path.write_bytes(pickle.dumps((name, args, kwargs)))
            return inner(*args, **kwargs)
        return call

    fit = recorded("fit", motions.fit)
    motions.fit = choice.fit = gyro.fit = fit
    joint = recorded("fit_g_sensitivity", gsens.fit_g_sensitivity)
    gsens.fit_g_sensitivity = gyro.fit_g_sensitivity = joint
    chosen = recorded("select_g_sensitivity", gsens.select_g_sensitivity)
    gsens.select_g_sensitivity = gyro.select_g_sensitivity = chosen


# -- 2. replay ---------------------------------------------------------------------------------
def _flat(x: Any, prefix: str = "") -> dict[str, Any]:
    """Every number of a result, by its dotted name (arrays as float arrays)."""
    import numpy as np  # noqa: PLC0415

    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {k: v for f in dataclasses.fields(x)
                for k, v in _flat(getattr(x, f.name), f"{prefix}{f.name}.").items()}
    if isinstance(x, dict):
        return {k: v for key, value in x.items()
                for k, v in _flat(value, f"{prefix}{key}.").items()}
    if x is None:
        return {}
    if isinstance(x, str):
        return {prefix[:-1]: x}
    return {prefix[:-1]: np.asarray(x, dtype=float)}


def replay(folder: Path, out: Path) -> None:
    """Run every recorded call on the tree this process imports; pickle the results."""
    from fieldcal.gyro import gsens, motions  # noqa: PLC0415

    functions = {"fit": motions.fit, "fit_g_sensitivity": gsens.fit_g_sensitivity,
                 "select_g_sensitivity": gsens.select_g_sensitivity}
    results: dict[str, dict[str, Any]] = {}
    for path in sorted(folder.glob("*.pkl")):
        name, args, kwargs = pickle.loads(path.read_bytes())
        try:
            results[path.name] = _flat(functions[name](*args, **kwargs))
        except Exception as err:  # noqa: BLE001 - a refusal is a result too, compared as text
            results[path.name] = {"error": f"{type(err).__name__}: {err}"}
    out.write_bytes(pickle.dumps(results))


# -- 3. compare --------------------------------------------------------------------------------
def _noise_free(x: dict[str, Any]) -> bool:
    import numpy as np  # noqa: PLC0415

    relative = [float(np.max(x[k] / np.abs(x[k[:-len("_sigma")]])))
                for k in x if k.endswith("scale_sigma")]
    return bool(relative) and min(relative) < 1e-10


def compare(before: dict[str, dict[str, Any]], after: dict[str, dict[str, Any]]
            ) -> dict[str, Any]:
    """The figures of the module docstring, step 3."""
    import numpy as np  # noqa: PLC0415

    worst: dict[str, tuple[float, str]] = collections.defaultdict(lambda: (0.0, ""))
    moved: dict[str, tuple[float, str]] = collections.defaultdict(lambda: (0.0, ""))
    sigma: dict[str, tuple[float, str]] = collections.defaultdict(lambda: (0.0, ""))
    texts, left_out = [], []
    for call in sorted(before):
        x, y, kind = before[call], after[call], call.split("-")[0]
        if "error" in x or "error" in y or set(x) != set(y):
            if x != y:
                texts.append(f"{call}: {x.get('error', 'a result')} / {y.get('error', 'a result')}")
            continue
        for key, a in x.items():
            b = y[key]
            if isinstance(a, str) or a.size == 0:
                if isinstance(a, str) and a != b:
                    texts.append(f"{call} {key}: {a!r} / {b!r}")
                continue
            scale = float(np.max(np.abs(a)))
            diff = float(np.max(np.abs(a - b)))
            rel = diff / scale if scale > 0 else (0.0 if diff == 0 else np.inf)
            worst[f"{kind}: {key}"] = max(worst[f"{kind}: {key}"], (rel, call))
        if _noise_free(x):
            left_out.append(call)
            continue
        for key in x:
            leaf, stem = key.rsplit(".", 1)[-1], key[:-len(key.rsplit(".", 1)[-1])]
            partner = stem + SIGMA_OF.get(leaf, "")
            if leaf in SIGMA_OF and partner in x and not (leaf == "offset" and kind == "fit"):
                s = x[partner]
                if leaf == "correction":
                    s = np.sqrt(np.clip(np.diag(s), 0.0, None)).reshape(3, 3)
                ok = s > 0
                if s.shape == x[key].shape and ok.any():
                    m = float(np.max(np.abs(x[key] - y[key])[ok] / s[ok]))
                    moved[f"{kind}: {key}"] = max(moved[f"{kind}: {key}"], (m, call))
            if leaf in SIGMAS and x[key].size and (x[key] > 0).any():
                ok = x[key] > 0
                r = float(np.max(np.abs(y[key] - x[key])[ok] / x[key][ok]))
                sigma[f"{kind}: {key}"] = max(sigma[f"{kind}: {key}"], (r, call))
    return {"worst": worst, "moved": moved, "sigma": sigma, "texts": texts,
            "left_out": left_out, "calls": collections.Counter(c.split("-")[0] for c in before)}


def _table(title: str, rows: dict[str, tuple[float, str]]) -> list[str]:
    lines = ["", f"### {title}", "", "| output | largest | call |", "|---|---|---|"]
    for key in sorted(rows, key=lambda k: (-rows[k][0], k)):
        lines.append(f"| {key} | {rows[key][0]:.3g} | {rows[key][1] or '(all equal)'} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", type=Path, required=True, help="the other source tree")
    parser.add_argument("--after", type=Path, default=SRC, help="the tree compared with it")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--tests", nargs="*", default=None,
                        help="test files to record the calls of (default: gyro and goldens)")
    parser.add_argument("--replay", nargs=2, type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.replay:
        replay(*args.replay)
        return
    tests = args.tests or sorted(str(p) for p in (HERE.parent / "tests").glob("test_gyro*.py"))
    tests += [] if args.tests else [str(HERE.parent / "tests" / "test_goldens.py")]
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        (folder / "calls").mkdir()
        env = {**os.environ, "PYTHONPATH": f"{args.before.resolve()}{os.pathsep}{HERE}",
               "GYRO_REPLAY_RECORD": str(folder / "calls")}
        # Only the calls count: a golden the after tree moved fails on the before tree, and a
        # test of a module the before tree lacks does not collect.
        subprocess.run([sys.executable, "-m", "pytest", *tests, "-p", "gyro_replay",
                        "-p", "no:cacheprovider", "-p", "no:xdist", "-q",
                        "--continue-on-collection-errors"], env=env, check=False,
                       cwd=HERE.parent, stdout=subprocess.DEVNULL)
        if not any((folder / "calls").iterdir()):
            raise SystemExit("The tests made no gyro fit to record.")
        got = {}
        for tree, src in (("before", args.before.resolve()), ("after", args.after.resolve())):
            out = folder / f"{tree}.pkl"
            subprocess.run([sys.executable, __file__, "--before", str(src), "--replay",
                            str(folder / "calls"), str(out)],
                           env={**os.environ, "PYTHONPATH": str(src)}, check=True)
            got[tree] = pickle.loads(out.read_bytes())
    _write(compare(got["before"], got["after"]), args)


def _write(found: dict[str, Any], args: argparse.Namespace) -> None:
    from _common import git_commit  # noqa: PLC0415

    now = dt.datetime.now(dt.timezone.utc)
    calls = ", ".join(f"{n} of {name}" for name, n in sorted(found["calls"].items()))
    lines = ["# The gyro's fits replayed on two trees", "",
             "`python3 bench/gyro_replay.py --before BEFORE/src"
             + ("" if args.after.resolve() == SRC else " --after AFTER/src")
             + f"` at {git_commit() or 'a checkout'}, {now:%Y-%m-%d %H:%M} UTC: {calls}, "
             "recorded as the gyro tests and the goldens make them, replayed on each tree "
             "(module docstring)."]
    lines += _table("Largest relative difference per output (max|a − b| / max|a|)",
                    found["worst"])
    lines += _table("Largest move of a fitted value, in its own 1σ", found["moved"])
    lines += _table("Largest relative change of a 1σ", found["sigma"])
    lines += ["", f"Left out of the two 1σ tables, noise-free fits (1σ below 1e-10 relative): "
              f"{', '.join(found['left_out']) or 'none'}.", "",
              f"Refusals, flags or names that differ: {len(found['texts'])}."]
    lines += [f"- {text}" for text in found["texts"]]
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
