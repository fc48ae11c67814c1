"""The house plan, checked: the core is a library (no I/O, no pipeline), imports go one
way without cycles, every module imports alone, running a case needs no plotting code,
and what a method *is* lives in the registry, not in ``if method == ...`` chains."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from mmsph_core.methods import METHODS

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mmsph_core", "pipeline")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path, top_level_only: bool) -> set[str]:
    """Modules of ours that ``name`` imports (at module level if ``top_level_only``)."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.If) and top_level_only:  # e.g. `if TYPE_CHECKING:` is not an import at run time
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            for a in node.names:  # `from pkg import module`
                if f"{mod}.{a.name}" in MODULES:
                    found.add(f"{mod}.{a.name}")
    return {m for m in found if m.split(".")[0] in PACKAGES or m.split(".")[0] in ("xarray", "netCDF4",
                                                                                   "matplotlib", "typer",
                                                                                   "pandas", "dask", "rich")}


def test_the_core_does_no_io_and_does_not_know_the_pipeline():
    for name, path in MODULES.items():
        if not name.startswith("mmsph_core"):
            continue
        bad = {m for m in _imports(name, path, top_level_only=False) if not m.startswith("mmsph_core")}
        assert not bad, f"{name} imports {sorted(bad)}: the core is numpy/scipy (numba) only"


def test_module_level_imports_have_no_cycles():
    graph = {name: {m for m in _imports(name, path, True) if m in MODULES and m != name}
             for name, path in MODULES.items()}
    # a package's __init__ importing its own submodules is the usual re-export, not a cycle
    for name in graph:
        graph[name] = {m for m in graph[name] if not m.startswith(name + ".")}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle.extend(stack[stack.index(nxt):] + [node, nxt] if nxt in stack else [node, nxt])
                return True
            if nxt not in state and visit(nxt, stack + [node]):
                return True
        state[node] = 2
        return False

    for name in sorted(graph):
        if name not in state and visit(name, []):
            break
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_every_module_imports_alone():
    """In one fresh interpreter, each module is imported with none of ours loaded before."""
    program = f"""
import importlib, sys
failed = []
for name in {sorted(MODULES)!r}:
    for loaded in [m for m in sys.modules if m.split('.')[0] in {PACKAGES!r}]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
    except Exception as exc:
        failed.append(f"{{name}}: {{type(exc).__name__}}: {{exc}}")
print("\\n".join(failed))
"""
    res = subprocess.run([sys.executable, "-c", program], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "", res.stdout


@pytest.mark.parametrize("scene, params", [
    ("derivatives", {"method": "mado", "n": 8, "order": 4}),
    ("stability", {"method": "lsq", "n": 8, "spectrum": False}),
])
def test_running_a_case_does_not_import_the_plots(scene, params):
    program = f"""
import sys
from pipeline.registry import get_scene
from pipeline.runner import run_case
sc = get_scene({scene!r})
case = {{k: p.default for k, p in sc.params.items()}}
case.update({params!r})
ds = run_case({scene!r}, case)
loaded = sorted(m for m in sys.modules if m.startswith(("matplotlib", "pipeline.plots")))
print(len(ds.data_vars), loaded)
"""
    res = subprocess.run([sys.executable, "-c", program], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    n_vars, loaded = res.stdout.strip().split(" ", 1)
    assert int(n_vars) > 0 and loaded == "[]", res.stdout


def _method_comparisons(path: Path) -> list[str]:
    """``x == "mado"``, ``x in ("fd", "ido")`` and the like, for the registered names."""
    names = set(METHODS)
    tree = ast.parse(path.read_text())
    hits = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Compare):
            continue
        for op, right in zip(node.ops, node.comparators):
            consts = []
            # `x == "mado"` either way round; `x in ("fd", "ido")` (not `"label" in rows`,
            # a membership test of a collection)
            sides = (right,) if isinstance(op, (ast.In, ast.NotIn)) else (node.left, right)
            for side in sides:
                if isinstance(side, ast.Constant) and isinstance(side.value, str):
                    consts.append(side.value)
                elif isinstance(side, (ast.Tuple, ast.List, ast.Set)):
                    consts += [e.value for e in side.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
            if isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) and names & set(consts):
                hits.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    return hits


def test_no_method_name_chains_in_the_pipeline():
    """What a method is (lattice, moments, targets, order) is asked of the registry."""
    hits = []
    for name, path in MODULES.items():
        if name.startswith("pipeline"):
            hits += _method_comparisons(path)
    assert not hits, "\n".join(hits)


def test_the_check_finds_a_method_chain(tmp_path):
    """The check above can fail."""
    bad = tmp_path / "bad.py"
    bad.write_text('def f(case, m, rows):\n    return (case["method"] in ("fd", "ido") or m != "mado" or m == "x"'
                   ' or "lsq" in rows)\n')
    hits = _method_comparisons(bad)
    assert len(hits) == 2, hits
