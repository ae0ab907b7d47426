"""Golden (snapshot) comparison of what users see: command output and written files.

A golden is the normalised text or JSON document of one output, stored in tests/goldens/.
Only what legitimately varies between runs is normalised (creation time, fieldcal's version,
temporary and checkout paths); every other difference fails with a readable diff, except
numerical noise (another BLAS or numpy): a JSON float may differ by rel 1e-9 (abs 1e-12), a
non-integer printed in text by one unit in its last printed digit (or rel 1e-9 for long
reprs); integers printed in text are counts and compared exactly. A sentence that fieldcal
wraps is compared re-joined: where it breaks depends on the length of the paths it names, which
differs between checkouts (/work/shared against /check/work/shared).
``pytest tests/test_goldens.py --update-goldens`` rewrites the goldens (tests/goldens/README.md).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from decimal import Decimal
from pathlib import Path
from typing import Any

from fieldcal import __version__

GOLDENS = Path(__file__).resolve().parent / "goldens"

#: JSON floats: equal within this (numerical noise of another BLAS or numpy).
REL, ABS = 1e-9, 1e-12

#: A time of creation as fieldcal writes it (ISO 8601, UTC).
CREATED = re.compile(r"\b\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(?:\.\d+)?Z")

#: A number as printed in text: not part of a word (x2, v7) nor of a dotted version.
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?!\w)")


class Paths:
    """The absolute paths a run's output may name, each replaced by a placeholder."""

    def __init__(self, **places: Path | None) -> None:
        # Longest first: a temporary folder may lie inside another placeholder's folder.
        self.places = sorted(((str(p), f"<{name}>") for name, p in places.items() if p),
                             key=lambda item: -len(item[0]))

    def text(self, text: str) -> str:
        for path, name in self.places:
            text = text.replace(path, name)
        text = CREATED.sub("<created>", text)
        return text.replace(f"fieldcal {__version__}", "fieldcal <version>")


def normalised_doc(doc: Any, paths: Paths) -> Any:
    """A JSON document with its creation time, version and paths replaced by placeholders."""
    if isinstance(doc, dict):
        return {key: "<created>" if key == "created" and isinstance(value, str)
                else normalised_doc(value, paths) for key, value in doc.items()}
    if isinstance(doc, list):
        return [normalised_doc(item, paths) for item in doc]
    if isinstance(doc, str):
        return paths.text(doc)
    return doc


def _json_differences(want: Any, got: Any, where: str = "$") -> list[str]:
    if isinstance(want, dict) and isinstance(got, dict):
        if list(want) != list(got):
            return [f"{where}: keys {list(want)} in the golden, {list(got)} now"]
        return [d for key in want for d in _json_differences(want[key], got[key],
                                                             f"{where}.{key}")]
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{where}: {len(want)} items in the golden, {len(got)} now"]
        return [d for k, (w, g) in enumerate(zip(want, got, strict=True))
                for d in _json_differences(w, g, f"{where}[{k}]")]
    numbers = (int, float)
    if (isinstance(want, numbers) and isinstance(got, numbers)
            and not isinstance(want, bool) and not isinstance(got, bool)):
        if type(want) is type(got) and math.isclose(want, got, rel_tol=REL, abs_tol=ABS):
            return []
        if type(want) is float and type(got) is float and math.isnan(want) and math.isnan(got):
            return []
    elif want == got and type(want) is type(got):
        return []
    return [f"{where}: golden {json.dumps(want)}, now {json.dumps(got)}"]


def _unit(token: str) -> Decimal:
    """One unit in the last printed digit of a number as printed (0.0012 -> 0.0001)."""
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return Decimal(1).scaleb(int(exponent or 0) - decimals)


def _same_number(want: str, got: str) -> bool:
    if want == got:
        return True
    if not any(c in token for token in (want, got) for c in ".eE"):
        return False  # integers count (samples, poses): no noise in them
    a, b = Decimal(want), Decimal(got)
    if abs(a - b) <= min(_unit(want), _unit(got)):  # 4e-05 and 3.9e-05; 9.99 and 10.0
        return True
    return math.isclose(float(a), float(b), rel_tol=REL, abs_tol=0)


def _tolerated(want: str, got: str) -> str:
    """``got`` with each number within tolerance of the golden's written as the golden's."""
    w_parts, g_parts = NUMBER.split(want), NUMBER.split(got)
    w_nums, g_nums = NUMBER.findall(want), NUMBER.findall(got)
    if w_parts != g_parts or len(w_nums) != len(g_nums):
        return got
    nums = [w if _same_number(w, g) else g for w, g in zip(w_nums, g_nums, strict=True)]
    return "".join(part + num for part, num in zip(g_parts, [*nums, ""], strict=True))


#: How fieldcal's text report continues a wrapped sentence (fieldcal.report's hanging indent).
CONTINUED = re.compile(r"\n {12}(?=\S)")


def _joined(text: str) -> list[str]:
    """The lines of ``text`` with each wrapped sentence joined back into one line."""
    return CONTINUED.sub(" ", text).splitlines()


def text_diff(want: str, got: str, name: str) -> str:
    """A unified diff of the golden text and this run's, after tolerated number noise and with
    wrapped sentences re-joined ('' if they agree)."""
    w_lines, g_lines = _joined(want), _joined(got)
    if len(w_lines) == len(g_lines):
        g_lines = [_tolerated(w, g) for w, g in zip(w_lines, g_lines, strict=True)]
    else:  # lines added or dropped: align the lines that are still there
        matcher = difflib.SequenceMatcher(None, [NUMBER.sub("#", s) for s in w_lines],
                                          [NUMBER.sub("#", s) for s in g_lines], autojunk=False)
        for block in matcher.get_matching_blocks():
            for k in range(block.size):
                i, j = block.a + k, block.b + k
                g_lines[j] = _tolerated(w_lines[i], g_lines[j])
    if w_lines == g_lines:
        return ""
    return "\n".join(difflib.unified_diff(w_lines, g_lines, f"golden {name}", "this run",
                                          lineterm=""))


class Goldens:
    """Compare outputs with tests/goldens/NAME, or (``update``) rewrite the goldens."""

    def __init__(self, update: bool) -> None:
        self.update = update

    def text(self, name: str, got: str) -> None:
        path = GOLDENS / name
        if self.update:
            path.write_text(got, encoding="utf-8")
            return
        assert path.exists(), f"no golden {name}: run pytest --update-goldens"
        diff = text_diff(path.read_text(encoding="utf-8"), got, name)
        assert not diff, f"{name} changed:\n{diff}"

    def json(self, name: str, got: Any) -> None:
        path = GOLDENS / name
        if self.update:
            path.write_text(json.dumps(got, indent=1, ensure_ascii=False) + "\n",
                            encoding="utf-8")
            return
        assert path.exists(), f"no golden {name}: run pytest --update-goldens"
        differences = _json_differences(json.loads(path.read_text(encoding="utf-8")), got)
        shown = "\n".join(differences[:40])
        more = f"\n... and {len(differences) - 40} more" if len(differences) > 40 else ""
        assert not differences, f"{name} changed ({len(differences)} values):\n{shown}{more}"
