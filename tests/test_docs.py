"""The Markdown files that ship with the project link only inside it, to files that exist.

Every relative link of every ``*.md`` in the repository (``[text](path)``, ``![alt](path)``,
reference definitions ``[id]: path`` and ``<a href="path">``) must name a file or folder of the
repository (tracked, or new and not ignored by git), without leaving it; an anchor
``#heading`` must name a heading of the target (as GitHub makes it). http(s) links are allowed;
other schemes and absolute paths are not.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parent.parent

_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,}).*?^ {0,3}\1[`~]*[ \t]*$", re.M | re.S)
_CODE_SPAN = re.compile(r"(`+)(?!`).+?(?<!`)\1(?!`)", re.S)
_INLINE = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*(<[^>]*>|[^\s()]*(?:\([^\s()]*\))?)"
                     r"(?:\s+(?:\"[^\"]*\"|'[^']*'|\([^)]*\)))?\s*\)")
_REFERENCE = re.compile(r"^ {0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)", re.M)
_HREF = re.compile(r"<a\s[^>]*?\bhref\s*=\s*(?:\"([^\"]*)\"|'([^']*)')", re.I)
_HEADING = re.compile(r"^ {0,3}#{1,6}[ \t]+(.*?)(?:[ \t]+#+)?[ \t]*$", re.M)
_HTML_ID = re.compile(r"<a\s[^>]*?\b(?:name|id)\s*=\s*[\"']([^\"']+)[\"']", re.I)
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def _prose(text: str) -> str:
    """Text without fenced code blocks and code spans, where links are not links."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def links(text: str) -> list[str]:
    """Every link target in Markdown ``text``, in order."""
    prose = _prose(text)
    found = [m.group(1) for m in _INLINE.finditer(prose)]
    found += [m.group(1) for m in _REFERENCE.finditer(prose)]
    found += [m.group(1) or m.group(2) for m in _HREF.finditer(prose)]
    return [t[1:-1] if t.startswith("<") and t.endswith(">") else t for t in found]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link reads as its text
    text = re.sub(r"<[^>]+>", "", text)
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(text: str) -> set[str]:
    """The anchors a Markdown document defines (duplicate headings get -1, -2, ...)."""
    seen: dict[str, int] = {}
    found = set()
    for match in _HEADING.finditer(_FENCE.sub("", text)):
        base = slug(match.group(1))
        count = seen.get(base, 0)
        seen[base] = count + 1
        found.add(base if count == 0 else f"{base}-{count}")
    found.update(m.group(1) for m in _HTML_ID.finditer(text))
    return found


def broken_links(root: Path, documents: list[str], tracked: set[str]) -> list[str]:
    """One line per bad link in ``documents`` (POSIX paths relative to ``root``).

    ``tracked`` is the set of files in the repository; a link may name one of them or a
    folder holding one.
    """
    folders = {str(parent) for name in tracked for parent in PurePosixPath(name).parents}
    problems = []
    for document in documents:
        text = (root / document).read_text(encoding="utf-8")
        for target in links(text):
            where = f"{document}: ({target})"
            if re.match(r"https?://", target):
                continue
            if _SCHEME.match(target):
                problems.append(f"{where} uses a scheme other than http(s)")
                continue
            path, _, anchor = target.partition("#")
            path = unquote(path)
            if path.startswith("/"):
                problems.append(f"{where} is an absolute path; use one relative to the file")
                continue
            if path:
                resolved = (root / document).parent / path
                try:
                    relative = resolved.resolve().relative_to(root.resolve()).as_posix()
                except ValueError:
                    problems.append(f"{where} leaves the repository")
                    continue
            else:
                relative = document
            if relative not in tracked and relative not in folders:
                problems.append(f"{where} names {relative}, which is not in the repository")
                continue
            if anchor and relative.endswith(".md") and relative in tracked:
                target_text = (root / relative).read_text(encoding="utf-8")
                if unquote(anchor).lower() not in anchors(target_text):
                    problems.append(f"{where}: {relative} has no heading #{anchor}")
    return problems


#: What a tree outside git holds that is not the project's (an unpacked sdist, a copy).
_NOT_OURS = {".git", ".venv", "__pycache__", ".hypothesis", ".pytest_cache", "build", "dist"}


def _repository_files() -> set[str]:
    """Tracked files, and new ones git does not ignore (about to be committed), that exist;
    outside a git checkout, the tree's files but its environments and caches."""
    try:
        listing = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                                  "--exclude-standard"], cwd=ROOT, capture_output=True,
                                 check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return {path.relative_to(ROOT).as_posix() for path in ROOT.rglob("*")
                if path.is_file() and not any(
                    part in _NOT_OURS or part.endswith(".egg-info")
                    for part in path.relative_to(ROOT).parts)}
    return {name for name in listing.decode("utf-8").split("\0")
            if name and (ROOT / name).is_file()}


def test_repository_docs_link_only_to_repository_files() -> None:
    files = _repository_files()
    documents = sorted(name for name in files if name.endswith(".md"))
    assert {"README.md", "docs/method.md", "docs/calibration-file.md"} <= set(documents)
    problems = broken_links(ROOT, documents, files)
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_every_kind_of_bad_link_is_reported(tmp_path: Path) -> None:
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    (tmp_path / "outside.md").write_text("# Outside\n", encoding="utf-8")
    (root / "docs" / "page.md").write_text(
        "# A page\n\n## Second: part (two)\n\n## A page\n", encoding="utf-8")
    (root / "untracked.md").write_text("# Here but not committed\n", encoding="utf-8")
    (root / "README.md").write_text(
        "\n".join([
            "[ok](docs/page.md) [ok](docs/page.md#second-part-two) [ok](docs/page.md#a-page-1)",
            "[ok](docs/) [ok](https://example.org/x) [ok](#top) ![ok](docs/page.md 'title')",
            "# Top",
            "`[code](missing-in-code-span.md)`",
            "```",
            "[code](missing-in-fence.md)",
            "```",
            "[missing](docs/missing.md)",
            "[escape](../outside.md)",
            "[absolute](/etc/passwd)",
            "[anchor](docs/page.md#no-such-heading)",
            "[untracked](untracked.md)",
            "[scheme](file:///etc/passwd)",
            "[self](#nowhere)",
            '<a href="docs/gone.md">html</a>',
            "[ref]: docs/absent.md",
        ]) + "\n", encoding="utf-8")
    tracked = {"README.md", "docs/page.md"}
    problems = broken_links(root, ["README.md", "docs/page.md"], tracked)
    assert [p.split(": (", 1)[1].split(")", 1)[0] for p in problems] == [
        "docs/missing.md", "../outside.md", "/etc/passwd", "docs/page.md#no-such-heading",
        "untracked.md", "file:///etc/passwd", "#nowhere", "docs/absent.md", "docs/gone.md"]


@pytest.mark.parametrize(("heading", "anchor"), [
    ("Speed and memory", "speed-and-memory"),
    ("The correction `calibrated = M (raw - b)`", "the-correction-calibrated--m-raw---b"),
    ("Step 2: the [Li–Griffiths](x.md) fit", "step-2-the-ligriffiths-fit"),
    ("cond(H) and coverage", "condh-and-coverage"),
])
def test_slug_follows_github(heading: str, anchor: str) -> None:
    assert slug(heading) == anchor
