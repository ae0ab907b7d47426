"""What the bench scripts share: the commit they measured and where the team's data are."""

from __future__ import annotations

import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent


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
