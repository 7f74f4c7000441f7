"""The package's layout: no import cycles between mdcad's modules (imports inside functions
included), so each stage can be read, tested and replaced from the bottom up; and the tests' layout:
every test file where tests/README.md says it goes, no two test modules with one name."""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "mdcad"
TESTS = ROOT / "tests"
CROSS_CUTTING = {"system", "golden"}  # tests/README.md: tests of no single package folder
MIRRORED = {"mdeval": ROOT / "mdeval", "tools": ROOT / "tools"}  # repository folders besides mdcad/


def _modules() -> dict[str, Path]:
    mods = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    return mods


def import_graph() -> dict[str, set[str]]:
    """module -> the mdcad modules it imports anywhere in its text (a package's own
    submodules excluded: a package importing its parts is no cycle)."""
    mods = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            absolute = isinstance(node, ast.ImportFrom) and node.level == 0
            if absolute and (node.module or "").startswith("mdcad"):
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    deps.add(resolve(full if full in mods else node.module))
            elif isinstance(node, ast.Import):
                deps.update(resolve(a.name) for a in node.names if a.name.startswith("mdcad"))
        graph[name] = {d for d in deps if d and d != name and not d.startswith(name + ".")}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_in_mdcad():
    graph = import_graph()
    assert {"mdcad.likelihood.opencl", "mdcad.sensors.base", "mdcad.sim.rig"} <= set(graph)
    assert "mdcad.likelihood.device" in graph["mdcad.likelihood.opencl"]  # the graph sees lazy imports
    assert cycles(graph) == []


def misplaced(paths: list[Path]) -> list[str]:
    """The test files (paths under tests/) that are not where tests/README.md puts them: in tests/
    itself only test_<module>.py of a module at mdcad's top level; tests/<a>/<b>/... mirrors
    mdcad/<a>/<b>/ (or mdeval/, tools/); tests/system/ and tests/golden/ hold the cross-cutting ones."""
    wrong = []
    for p in paths:
        rel = p.relative_to(TESTS)
        folders = rel.parts[:-1]
        if not folders:
            ok = (PKG / f"{p.stem.removeprefix('test_')}.py").is_file()
        elif folders[0] in CROSS_CUTTING:
            ok = True
        elif folders[0] in MIRRORED:
            ok = MIRRORED[folders[0]].joinpath(*folders[1:]).is_dir()
        else:
            ok = any(PKG.joinpath(*folders).glob("*.py"))
        if not ok:
            wrong.append(rel.as_posix())
    return wrong


def test_the_placement_check_finds_a_misplaced_test():
    good = ["test_config.py", "fusion/test_a.py", "tracker/proposals/test_b.py", "system/test_c.py",
            "golden/test_d.py", "mdeval/test_e.py", "tools/test_f.py"]  # fmt: skip
    bad = ["test_nothing.py", "nowhere/test_g.py", "tracker/nowhere/test_h.py", "tools/nowhere/test_i.py"]
    assert misplaced([TESTS / p for p in good + bad]) == bad


def test_every_test_file_mirrors_a_package_folder_or_is_cross_cutting():
    tests = sorted(TESTS.rglob("test_*.py"))
    assert len(tests) > 50 and TESTS / "system" / "test_layout.py" in tests
    assert misplaced(tests) == [], "see tests/README.md for where a test goes"


def test_no_two_test_modules_share_a_name():
    """Without __init__.py files pytest imports each test module by its file name: two equal names
    in two folders would clash."""
    names = Counter(p.name for p in TESTS.rglob("*.py"))
    assert names["conftest.py"] == 1
    assert [n for n, k in names.items() if k > 1] == []
