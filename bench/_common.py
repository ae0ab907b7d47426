"""What the bench scripts share: the commit they measured, where the team's data are, how a
child process is timed and how a script writes its section of a results file."""

from __future__ import annotations

import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: In a fresh process: run a command in a child, print its wall and CPU (user + system) time,
#: as 'wall S' and 'cpu S' lines.
CHILD = r"""
import resource, subprocess, sys, time
start = time.perf_counter()
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print("wall", time.perf_counter() - start)
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
print("cpu", usage.ru_utime + usage.ru_stime)
"""


def git_commit() -> str:
    """The short hash of the checkout the bench runs in ('' outside git)."""
    done = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=False)
    return done.stdout.strip()


def shared_data(given: str | Path | None = None) -> Path:
    """The real recordings: ``given``, else ``shared/data`` beside the checkout (a worktree
    sits one level deeper), else /work/shared/data."""
    candidates = [Path(given)] if given else []
    candidates += [up / "shared" / "data" for up in (HERE.parent.parent, HERE.parent.parent.parent)]
    return next((c for c in candidates if c.is_dir()), Path("/work/shared/data"))


def write_section(path: Path, lines: list[str]) -> None:
    """Put ``lines`` (their first and last the section's markers) into a results file.

    The section replaces the one between the same markers, or is appended; the rest of the
    file (other scripts' sections, notes written by hand) is kept as it is.
    """
    begin, end = lines[0], lines[-1]
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if begin in text and end in text:
        text = text[:text.index(begin)] + text[text.index(end) + len(end) + 1:]
    path.write_text(text.rstrip("\n") + "\n\n" + "\n".join(lines) + "\n", encoding="utf-8")
