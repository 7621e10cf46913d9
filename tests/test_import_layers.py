"""Imports run one way: commands -> features -> policy -> data -> model -> shared.

The layer of every module is written down once, in docs/architecture.md ("Layers"); this test reads that table,
walks every import of the two packages with `ast` (module level and inside functions alike, nothing is run) and
fails on a module the table does not place, on a lower layer importing a higher one, and on any import cycle.
"""

from __future__ import annotations

import ast
import fnmatch
import re
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("lerobot_depth_wm", "dataset_conversion")
ROOT_MODULES = ("lerobot_policy_depth_wm.py",)


@dataclass(frozen=True)
class Edge:
    source: str  # importing module (dotted)
    target: str  # imported module (dotted)
    path: str  # importing file, relative to the repository
    line: int


def read_layers(doc: Path) -> list[tuple[str, list[str]]]:
    """The ```layers block of `doc`: `name: pattern pattern ...` lines, highest layer first."""
    block = re.search(r"```layers\n(.*?)```", doc.read_text(), re.S)
    assert block, f"{doc} has no ```layers block"
    layers = []
    for line in block.group(1).splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, patterns = line.split(":", 1)
            layers.append((name.strip(), patterns.split()))
    return layers


def layer_of(path: str, layers: list[tuple[str, list[str]]]) -> int | None:
    """Index of `path`'s layer (0 = highest): a file pattern (fnmatch) wins over a folder (`dir/`), and a longer
    folder over a shorter one. None when no entry places it."""
    for i, (_, patterns) in enumerate(layers):
        if any(not p.endswith("/") and fnmatch.fnmatch(path, p) for p in patterns):
            return i
    folders = [(len(p), i) for i, (_, patterns) in enumerate(layers) for p in patterns
               if p.endswith("/") and path.startswith(p)]
    return max(folders)[1] if folders else None


def module_files(root: Path) -> dict[str, str]:
    """Dotted module name -> file path relative to `root`, for the packages and the root modules."""
    found = {}
    files = [root / f for f in ROOT_MODULES if (root / f).is_file()]
    for package in PACKAGES:
        files += sorted((root / package).rglob("*.py"))
    for file in files:
        rel = file.relative_to(root).as_posix()
        parts = rel[:-3].split("/")
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = rel
    return found


def import_edges(root: Path, modules: dict[str, str]) -> list[Edge]:
    """Every import of one of `modules` by one of them, wherever it is written in the file."""
    edges = []
    for name, rel in modules.items():
        is_package = rel.endswith("__init__.py")
        for node in ast.walk(ast.parse((root / rel).read_text(), rel)):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: resolve against this module's package
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[: len(base) - node.level + 1]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                # `from pkg import mod` imports the module pkg.mod; `from mod import name` imports mod
                targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in modules else module for a in node.names]
            for target in targets:
                while target and target not in modules and "." in target:
                    target = target.rsplit(".", 1)[0]  # `import a.b.attr` forms
                if target in modules and target != name:
                    edges.append(Edge(name, target, rel, node.lineno))
    return edges


def upward_imports(edges: list[Edge], modules: dict[str, str], layers) -> list[str]:
    names = [n for n, _ in layers]
    problems = []
    for e in edges:
        low, high = layer_of(modules[e.source], layers), layer_of(modules[e.target], layers)
        if low is not None and high is not None and high < low:
            problems.append(f"{e.path}:{e.line} ({names[low]}) imports {e.target} ({names[high]})")
    return problems


def cycles(edges: list[Edge]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.source, set()).add(e.target)
        graph.setdefault(e.target, set())
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


LAYERS = read_layers(REPO / "docs" / "architecture.md")


def test_every_module_has_a_layer():
    unplaced = [rel for rel in module_files(REPO).values() if layer_of(rel, LAYERS) is None]
    assert not unplaced, f"modules the ```layers table of docs/architecture.md does not place: {unplaced}"


def test_no_lower_layer_imports_a_higher_one():
    modules = module_files(REPO)
    problems = upward_imports(import_edges(REPO, modules), modules, LAYERS)
    assert not problems, "imports against the layer order (docs/architecture.md, Layers):\n" + "\n".join(problems)


def test_no_import_cycle_lazy_imports_included():
    found = cycles(import_edges(REPO, module_files(REPO)))
    assert not found, f"import cycles: {found}"


def test_the_checker_finds_an_upward_import_a_cycle_and_an_unplaced_module(tmp_path):
    """The three checks above on a small tree with one problem of each kind."""
    pkg = tmp_path / "lerobot_depth_wm"
    (pkg / "common").mkdir(parents=True)
    (pkg / "eval").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "common" / "__init__.py").write_text("")
    (pkg / "common" / "errors.py").write_text("def f():\n    from lerobot_depth_wm.eval import report\n")  # lazy, upward
    (pkg / "eval" / "__init__.py").write_text("")
    (pkg / "eval" / "report.py").write_text("from lerobot_depth_wm.common.errors import f\nfrom . import suite\n")
    (pkg / "eval" / "suite.py").write_text("from lerobot_depth_wm.eval.report import x\n")
    (pkg / "stray.py").write_text("")
    layers = [("features", ["lerobot_depth_wm/eval/"]), ("shared", ["lerobot_depth_wm/common/", "lerobot_depth_wm/__init__.py"])]
    modules = module_files(tmp_path)
    edges = import_edges(tmp_path, modules)
    assert upward_imports(edges, modules, layers) == [
        "lerobot_depth_wm/common/errors.py:2 (shared) imports lerobot_depth_wm.eval.report (features)"
    ]
    assert sorted(map(sorted, cycles(edges))) == [
        ["lerobot_depth_wm.common.errors", "lerobot_depth_wm.eval.report", "lerobot_depth_wm.eval.suite"]
    ]
    assert [r for r in modules.values() if layer_of(r, layers) is None] == ["lerobot_depth_wm/stray.py"]


def test_layer_table_names_real_folders():
    """Every folder of the table exists (a renamed folder must not silently leave the table behind)."""
    for _, patterns in LAYERS:
        for p in patterns:
            if p.endswith("/"):
                assert (REPO / p).is_dir(), f"docs/architecture.md ```layers names {p}, which does not exist"
