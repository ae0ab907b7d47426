"""The package's shape, checked from its source without importing it (issue 18).

- Layers: docs/architecture.md's table of layers is the one statement of which module may import
  which; a module imports only modules of its own layer or of a layer listed before it. Every
  ``fieldcal`` import counts: at module level, inside functions (lazy), under ``TYPE_CHECKING``,
  absolute or relative, and a string that names a module (``import_module``, a lazy table).
- No import cycle between modules (the same imports count).
- No module over 800 lines (the generated validator ``_schema_v1.py`` aside), no function over
  80 (its docstring aside), no class name defined in two modules.
- The page names only modules (``io.csv``) and names (``recording.Recording``) that exist.

Each checker takes a package folder and returns one readable line per problem, so that the
tests at the end can show it failing on a small package made in ``tmp_path``.
"""

from __future__ import annotations

import ast
import functools
import re
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "src" / "fieldcal"
DOC = ROOT / "docs" / "architecture.md"

MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 80
#: Written by scripts/gen-schema-validator, not by hand: exempt from the size limits.
GENERATED = frozenset({"_schema_v1.py"})
#: Names any module may import from the root package: its module-level code imports nothing of
#: the package (its public names resolve on first use), so reading them forms no cycle and pulls
#: in no higher layer.
FROM_ROOT = frozenset({"__version__"})

Layers = list[tuple[str, tuple[str, ...]]]


# -- the table ---------------------------------------------------------------------------------

_ROW = re.compile(r"^\|(.*)\|\s*$")
_NAME = re.compile(r"`([^`]+)`")


def read_layers(text: str) -> Layers:
    """The table under the heading ``## Layers`` of a Markdown page, lowest layer first: each row
    is ``| layer | `module`, `package`, ... | ... |``; ``__init__`` names the root package."""
    layers: Layers = []
    _, found, section = text.partition("\n## Layers\n")
    assert found, "docs/architecture.md has no '## Layers' section"
    rows = [_ROW.match(line) for line in section.lstrip("\n").splitlines()]
    for number, row in enumerate(rows):
        if row is None:
            break
        cells = [cell.strip() for cell in row.group(1).split("|")]
        if number < 2:  # the header and its |---| line
            continue
        layers.append((cells[0], tuple(_NAME.findall(cells[1]))))
    assert layers, "docs/architecture.md's '## Layers' section starts with no table"
    return layers


# -- the package -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Module:
    name: str  # dotted: "fieldcal.io.csv"; a package by its own name
    path: Path
    shown: str  # the path in messages
    is_package: bool
    source: str
    tree: ast.Module


def read_package(folder: Path, root: Path) -> dict[str, Module]:
    """Every module of the package in ``folder``, by dotted name; paths shown relative to
    ``root``."""
    modules = {}
    for path in sorted(folder.rglob("*.py")):
        parts = path.relative_to(folder.parent).with_suffix("").parts
        is_package = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_package else parts)
        source = path.read_text(encoding="utf-8")
        modules[name] = Module(name, path, path.relative_to(root).as_posix(), is_package,
                               source, ast.parse(source, filename=str(path)))
    return modules


@dataclass(frozen=True)
class Import:
    source: str
    target: str
    shown: str  # the importer's path in messages
    line: int
    name: str = ""  # what ``from target import name`` takes when it is no module
    missing: str = ""  # the module named when the package has none of that name

    @property
    def where(self) -> str:
        return f"{self.shown}:{self.line}"


def _docstrings(tree: ast.Module) -> set[int]:
    """The ids of the docstring nodes in ``tree`` (text, not module names)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                found.add(id(body[0].value))
    return found


def _owner(name: str, modules: dict[str, Module]) -> str | None:
    """The module that ``import name`` loads: ``name`` or its longest prefix in the package."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in modules:
            return candidate
    return None


def _imported(module: Module, node: ast.AST, modules: dict[str, Module],
              top: str) -> Iterator[tuple[str, str, str]]:
    """The package's modules that the statement or string ``node`` of ``module`` imports.

    Each with the name a ``from`` import takes from it when that name is no module, and the
    module the statement names when the package has no such module ('' for either).
    """
    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name == top or alias.name.startswith(top + "."):
                owner = _owner(alias.name, modules)
                if owner is not None:
                    yield owner, "", "" if owner == alias.name else alias.name
    elif isinstance(node, ast.ImportFrom):
        if node.level:
            package = module.name if module.is_package else module.name.rpartition(".")[0]
            base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1])
            base = f"{base}.{node.module}" if node.module else base
        else:
            base = node.module or ""
        if base != top and not base.startswith(top + "."):
            return
        for alias in node.names:
            if f"{base}.{alias.name}" in modules:
                yield f"{base}.{alias.name}", "", ""
            elif not (base == top and alias.name in FROM_ROOT):
                owner = _owner(base, modules)
                if owner is not None:
                    yield owner, alias.name, "" if owner == base else base
    elif isinstance(node, ast.Constant) and isinstance(node.value, str):
        if node.value.startswith(top + ".") and node.value in modules:
            yield node.value, "", ""


def read_imports(modules: dict[str, Module]) -> list[Import]:
    """Every import of a module of the package by another, lazy ones and strings included."""
    found = []
    for module in modules.values():
        top = module.name.partition(".")[0]
        skip = _docstrings(module.tree)
        for node in ast.walk(module.tree):
            if not isinstance(node, ast.Import | ast.ImportFrom | ast.Constant) or id(node) in skip:
                continue
            for target, name, missing in _imported(module, node, modules, top):
                if target != module.name:
                    found.append(Import(module.name, target, module.shown,
                                        getattr(node, "lineno", 0), name, missing))
    return sorted(found, key=lambda link: (link.shown, link.line, link.target))


# -- the checks --------------------------------------------------------------------------------

def _entry(module: str) -> str:
    """How the table names ``module``: relative to the root package, which is ``__init__``."""
    return module.partition(".")[2] if "." in module else "__init__"


def _layer_of(module: str, layers: Layers) -> int | None:
    """The index of the layer that holds ``module`` (the longest entry that is it or holds it)."""
    name = _entry(module)
    best: tuple[int, int] | None = None
    for index, (_, entries) in enumerate(layers):
        for entry in entries:
            if name == entry or name.startswith(entry + "."):
                if best is None or len(entry) > best[1]:
                    best = (index, len(entry))
    return None if best is None else best[0]


def check_table(modules: dict[str, Module], layers: Layers) -> list[str]:
    """Every module in a layer; every entry of the table naming a module, once."""
    problems = []
    top = next(iter(modules)).partition(".")[0]
    seen: dict[str, str] = {}
    for layer, entries in layers:
        for entry in entries:
            if entry in seen:
                problems.append(f"the table lists `{entry}` twice ({seen[entry]}, {layer})")
            seen[entry] = layer
            name = top if entry == "__init__" else f"{top}.{entry}"
            if name not in modules:
                problems.append(f"the table's layer {layer!r} lists `{entry}`, but there is no "
                                f"module or package {name}")
    for module in modules.values():
        if _layer_of(module.name, layers) is None:
            problems.append(f"{module.shown} ({module.name}) is in no layer: add it to the "
                            "table of docs/architecture.md")
    return problems


def check_layers(modules: dict[str, Module], layers: Layers) -> list[str]:
    """One line per import of a module of a higher layer than the importer's."""
    problems = []
    for link in read_imports(modules):
        if link.missing:
            problems.append(f"{link.where}: {link.source} imports {link.missing}, which is no "
                            "module of the package")
            continue
        source = _layer_of(link.source, layers)
        target = _layer_of(link.target, layers)
        if source is not None and target is not None and target > source:
            what = f"{link.name} from {link.target}" if link.name else link.target
            problems.append(f"{link.where}: {link.source} (layer {layers[source][0]!r}) imports "
                            f"{what} (layer {layers[target][0]!r}, higher)")
    return problems


def _components(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of ``graph`` (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return components


def _cycle(start: str, graph: dict[str, set[str]], inside: set[str]) -> list[str]:
    """A shortest path from ``start`` back to itself within ``inside`` (breadth first)."""
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(graph[node] & inside):
                if child == start:  # node is reached from start: walk back to it
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if child not in previous:
                    previous[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"{start} is on no cycle")


def check_cycles(modules: dict[str, Module]) -> list[str]:
    """One line per group of modules that import each other, with one cycle through it."""
    graph: dict[str, set[str]] = {name: set() for name in modules}
    where: dict[tuple[str, str], str] = {}
    for link in read_imports(modules):
        if link.missing:  # check_layers reports it; no edge to the package that lacks it
            continue
        graph[link.source].add(link.target)
        where.setdefault((link.source, link.target), link.where)
    problems = []
    for component in _components(graph):
        if len(component) < 2:
            continue
        path = _cycle(component[0], graph, set(component))
        steps = " -> ".join(f"{a} ({where[a, b]})" for a, b in pairwise(path))
        steps += f" -> {path[-1]}"
        problems.append(f"import cycle among {', '.join(component)}: {steps}")
    return problems


def check_module_sizes(modules: dict[str, Module]) -> list[str]:
    """One line per hand-written module over MAX_MODULE_LINES lines."""
    return [f"{module.shown} has {count} lines (at most {MAX_MODULE_LINES}): split it"
            for module in modules.values() if module.path.name not in GENERATED
            for count in [len(module.source.splitlines())] if count > MAX_MODULE_LINES]


def _functions(node: ast.AST, prefix: str) -> Iterator[tuple[str, ast.AST]]:
    """Every function under ``node`` with its qualified name (``Class.method``, ``f.inner``)."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
            yield prefix + child.name, child
            yield from _functions(child, f"{prefix}{child.name}.")
        elif isinstance(child, ast.ClassDef):
            yield from _functions(child, f"{prefix}{child.name}.")
        else:
            yield from _functions(child, prefix)


def _function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from ``def`` to the function's last, its docstring aside (documentation is not
    what makes a function too long to read)."""
    count = (node.end_lineno or node.lineno) - node.lineno + 1
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and \
            isinstance(first.value.value, str):
        count -= (first.end_lineno or first.lineno) - first.lineno + 1
    return count


def check_function_sizes(modules: dict[str, Module]) -> list[str]:
    """One line per function over MAX_FUNCTION_LINES lines (:func:`_function_lines`)."""
    problems = []
    for module in modules.values():
        if module.path.name in GENERATED:
            continue
        for name, node in _functions(module.tree, ""):
            assert isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            count = _function_lines(node)
            if count > MAX_FUNCTION_LINES:
                problems.append(f"{module.shown}:{node.lineno}: {name}() has {count} lines "
                                f"(at most {MAX_FUNCTION_LINES})")
    return problems


def check_class_names(modules: dict[str, Module]) -> list[str]:
    """One line per class name that more than one module defines."""
    defined: dict[str, dict[str, str]] = {}
    for module in modules.values():
        for node in ast.walk(module.tree):
            if isinstance(node, ast.ClassDef):
                defined.setdefault(node.name, {}).setdefault(module.name,
                                                             f"{module.shown}:{node.lineno}")
    return [f"class {name} is defined in {len(places)} modules: "
            f"{', '.join(sorted(places.values()))}; one name, one class"
            for name, places in sorted(defined.items()) if len(places) > 1]


_DOTTED = re.compile(r"`([a-z_]\w*(?:\.[A-Za-z_]\w*)+)`")


def _bound(module: Module) -> set[str]:
    """The names ``module`` binds at its top level: defs, classes, assignments, imports."""
    names = set()
    for node in module.tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(t.id for t in targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names.update((alias.asname or alias.name).partition(".")[0] for alias in node.names)
    return names


def check_doc_names(text: str, modules: dict[str, Module]) -> list[str]:
    """One line per dotted name in backticks (``io.csv``, ``recording.Recording``) whose first
    part is a module of the package but which names no module of it, nor a name one binds."""
    top = next(iter(modules)).partition(".")[0]
    problems = []
    for dotted in dict.fromkeys(_DOTTED.findall(_prose_and_tables(text))):
        if f"{top}.{dotted.partition('.')[0]}" not in modules:
            continue  # not a module path (a file name, another package's name)
        owner = _owner(f"{top}.{dotted}", modules)
        rest = f"{top}.{dotted}"[len(owner or "") + 1:]
        if owner is None or (rest and ("." in rest or rest not in _bound(modules[owner]))):
            problems.append(f"docs/architecture.md names `{dotted}`, which {top} has neither as "
                            "a module nor as a name a module defines")
    return problems


def _prose_and_tables(text: str) -> str:
    """The page without its fenced code blocks (whose names are examples)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)


# -- the package as it is ----------------------------------------------------------------------

@functools.cache
def _fieldcal() -> dict[str, Module]:
    return read_package(PACKAGE, ROOT)


@functools.cache
def _layers() -> Layers:
    return read_layers(DOC.read_text(encoding="utf-8"))


def _report(problems: list[str], what: str) -> str:
    return f"{len(problems)} {what}:\n" + "\n".join(problems)


def test_every_module_is_in_one_layer_of_the_table() -> None:
    problems = check_table(_fieldcal(), _layers())
    assert not problems, _report(problems, "mismatches between docs/architecture.md and src")


def test_modules_import_only_their_own_layer_or_lower() -> None:
    problems = check_layers(_fieldcal(), _layers())
    assert not problems, _report(problems, "imports of a higher layer")


def test_no_import_cycle() -> None:
    problems = check_cycles(_fieldcal())
    assert not problems, _report(problems, "import cycles")


def test_no_module_over_the_line_limit() -> None:
    problems = check_module_sizes(_fieldcal())
    assert not problems, _report(problems, "modules too long")


def test_no_function_over_the_line_limit() -> None:
    problems = check_function_sizes(_fieldcal())
    assert not problems, _report(problems, "functions too long")


def test_no_class_name_defined_in_two_modules() -> None:
    problems = check_class_names(_fieldcal())
    assert not problems, _report(problems, "class names defined twice")


def test_the_page_names_only_modules_and_names_that_exist() -> None:
    problems = check_doc_names(DOC.read_text(encoding="utf-8"), _fieldcal())
    assert not problems, _report(problems, "stale names in docs/architecture.md")


def test_the_root_package_imports_nothing_of_fieldcal_when_it_loads() -> None:
    # What makes FROM_ROOT safe: its public names resolve on first use (__getattr__).
    root = _fieldcal()["fieldcal"]
    loaded = [node for node in root.tree.body if isinstance(node, ast.Import | ast.ImportFrom)
              and any(name == "fieldcal" or name.startswith("fieldcal.") for name in
                      ([a.name for a in node.names] if isinstance(node, ast.Import)
                       else ["fieldcal" if node.level else node.module or ""]))]
    assert not loaded, f"src/fieldcal/__init__.py:{loaded[0].lineno} imports fieldcal on load"


def test_the_shells_are_on_top_and_only_they_may_run_a_simulation() -> None:
    layers = _layers()
    assert layers[0][0] == "base", layers[0]
    assert layers[-1][0] == "shells" and {"__init__", "__main__", "cli"} <= set(layers[-1][1])
    assert layers[-2] == ("simulate", ("simulate",)), layers[-2]


# -- each check can fail -----------------------------------------------------------------------

def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, Module]:
    for name, text in files.items():
        path = tmp_path / "pkg" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return read_package(tmp_path / "pkg", tmp_path)


_TABLE = """\
# A page

## Layers

| Layer | Modules | Holds |
| --- | --- | --- |
| low | `base`, `sub` | the base |
| high | `top`, `__init__` | the rest |

Text after the table.
"""


def test_the_table_is_read_lowest_layer_first() -> None:
    assert read_layers(_TABLE) == [("low", ("base", "sub")), ("high", ("top", "__init__"))]


def test_an_import_of_a_higher_layer_is_reported_however_it_is_written(tmp_path: Path) -> None:
    modules = _package(tmp_path, {
        "__init__.py": "from pkg import base\n",
        "top.py": "from pkg import base\n",
        "base.py": "\n".join([
            "'''Mentions \"pkg.top\" in its docstring, which is no import.'''",
            "import pkg.top",
            "def lazy():",
            "    from . import top",
            "    from pkg.top import thing",
            "    return 'pkg.top'",
            "from pkg import __version__",
            "if TYPE_CHECKING:",
            "    import pkg.top as typed",
        ]) + "\n",
        "sub/__init__.py": "from ..top import thing\n",
        "sub/deep.py": "from .. import top\nfrom pkg.gone import f\nimport pkg.sub.gone\n",
    })
    problems = check_layers(modules, read_layers(_TABLE))
    assert [p.split(": ", 1)[0] for p in problems] == [
        "pkg/base.py:2", "pkg/base.py:4", "pkg/base.py:5", "pkg/base.py:6", "pkg/base.py:9",
        "pkg/sub/__init__.py:1", "pkg/sub/deep.py:1", "pkg/sub/deep.py:2", "pkg/sub/deep.py:3"]
    assert problems[0] == ("pkg/base.py:2: pkg.base (layer 'low') imports pkg.top "
                           "(layer 'high', higher)")
    assert problems[2] == ("pkg/base.py:5: pkg.base (layer 'low') imports thing from pkg.top "
                           "(layer 'high', higher)")
    assert problems[-2:] == [
        "pkg/sub/deep.py:2: pkg.sub.deep imports pkg.gone, which is no module of the package",
        "pkg/sub/deep.py:3: pkg.sub.deep imports pkg.sub.gone, which is no module of the package"]


def test_a_module_outside_the_table_and_a_stale_entry_are_reported(tmp_path: Path) -> None:
    modules = _package(tmp_path, {"__init__.py": "", "base.py": "", "top.py": "",
                                  "stray.py": ""})
    assert check_table(modules, read_layers(_TABLE)) == [
        "the table's layer 'low' lists `sub`, but there is no module or package pkg.sub",
        "pkg/stray.py (pkg.stray) is in no layer: add it to the table of "
        "docs/architecture.md"]


def test_an_import_cycle_is_reported_lazy_imports_included(tmp_path: Path) -> None:
    modules = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from pkg import b\n",
        "b.py": "def later():\n    from pkg import c\n",
        "c.py": "import pkg.a\n",
        "d.py": "from pkg import a\n",
    })
    assert check_cycles(modules) == [
        "import cycle among pkg.a, pkg.b, pkg.c: pkg.a (pkg/a.py:1) -> pkg.b (pkg/b.py:2) "
        "-> pkg.c (pkg/c.py:1) -> pkg.a"]


def test_a_package_importing_its_own_modules_is_no_cycle(tmp_path: Path) -> None:
    modules = _package(tmp_path, {
        "__init__.py": "", "sub/__init__.py": "from pkg.sub.x import f\n",
        "sub/x.py": "from pkg.sub import y\ndef f(): pass\n", "sub/y.py": "",
    })
    assert check_cycles(modules) == []


def test_long_modules_and_functions_are_reported(tmp_path: Path) -> None:
    body = "".join(f"    x = {i}\n" for i in range(MAX_FUNCTION_LINES - 1))
    modules = _package(tmp_path, {
        "__init__.py": "",
        "ok.py": "def fits():\n" + body,
        "documented.py": "def fits():\n    \"\"\"Docs.\n\n    More.\n    \"\"\"\n" + body,
        "long.py": "x = 1\n" * (MAX_MODULE_LINES + 1),
        "_schema_v1.py": "x = 1\n" * (MAX_MODULE_LINES + 1) + "def big():\n" + body * 2,
        "nested.py": "class K:\n    def method(self):\n        def inner():\n" +
                     body.replace("    ", "            ") + "            pass\n",
    })
    assert check_module_sizes(modules) == ["pkg/long.py has 801 lines (at most 800): split it"]
    assert check_function_sizes(modules) == [
        "pkg/nested.py:2: K.method() has 82 lines (at most 80)",
        "pkg/nested.py:3: K.method.inner() has 81 lines (at most 80)"]


def test_a_class_name_defined_in_two_modules_is_reported(tmp_path: Path) -> None:
    modules = _package(tmp_path, {
        "__init__.py": "", "a.py": "class Verdict:\n    pass\nclass Only:\n    pass\n",
        "b.py": "def f():\n    class Verdict:\n        pass\n",
    })
    assert check_class_names(modules) == [
        "class Verdict is defined in 2 modules: pkg/a.py:1, pkg/b.py:2; one name, one class"]


def test_a_stale_name_on_the_page_is_reported(tmp_path: Path) -> None:
    modules = _package(tmp_path, {
        "__init__.py": "", "io/__init__.py": "", "io/csv.py": "def read():\n    pass\n",
        "rec.py": "from dataclasses import dataclass\nLIMIT = 3\nclass Recording:\n    pass\n",
    })
    page = ("`io.csv`, `io.csv.read`, `rec.Recording`, `rec.LIMIT`, `rec.dataclass`, "
            "`_schema_v1.py`, `other.thing`, `io.gone`, `rec.Gone`, `io.csv.read.x`\n"
            "```\n`io.example`\n```\n")
    assert [p.split("`")[1] for p in check_doc_names(page, modules)] == [
        "io.gone", "rec.Gone", "io.csv.read.x"]
