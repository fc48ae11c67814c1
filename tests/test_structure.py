"""Topic: the house plan, checked. The core is a library (no I/O, no pipeline), imports go
one way without cycles (counting imports inside functions), every module imports alone, is
short and opens with its role, running a case needs no plotting code, the executors of a
sweep only compute, what a method *is* lives in the registry, not in
``if method == ...`` chains (nor in a benchmark's own builder calls), and the tests mirror
the modules: ``tests/core/**/test_<m>.py`` tests ``mmsph_core/**/<m>.py``,
``tests/pipeline/**/test_<m>.py`` tests ``pipeline/**/<m>.py``, and no test file imports
another (their shared helpers are ``tests/support``)."""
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


def _is_type_checking(test: ast.expr) -> bool:
    """``if TYPE_CHECKING:`` or ``if typing.TYPE_CHECKING:``."""
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.Module, top_level_only: bool, type_checking: bool) -> list[ast.stmt]:
    """The import statements of a module: at module level only (no ``if`` blocks), or
    anywhere (inside functions too), with or without the body of ``if TYPE_CHECKING:``
    (its ``else:`` runs, so it counts)."""
    if top_level_only:  # e.g. `if TYPE_CHECKING:` is not an import at run time
        return [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    found: list[ast.stmt] = []
    todo: list[ast.AST] = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        elif isinstance(node, ast.If) and not type_checking and _is_type_checking(node.test):
            todo.extend(node.orelse)
        else:
            todo.extend(ast.iter_child_nodes(node))
    return found


def _imported_names(name: str, path: Path, modules, top_level_only: bool,
                    type_checking: bool = True) -> set[str]:
    """Every module name that module ``name`` (file ``path``) imports; ``from pkg import
    sub`` also names ``pkg.sub`` when that is one of ``modules``."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in _import_nodes(tree, top_level_only, type_checking):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        else:
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            for a in node.names:  # `from pkg import module`
                if f"{mod}.{a.name}" in modules:
                    found.add(f"{mod}.{a.name}")
    return found


def _imports(name: str, path: Path, top_level_only: bool) -> set[str]:
    """Modules of ours that ``name`` imports (at module level if ``top_level_only``)."""
    found = _imported_names(name, path, MODULES, top_level_only)
    return {m for m in found if m.split(".")[0] in PACKAGES or m.split(".")[0] in ("xarray", "netCDF4",
                                                                                   "matplotlib", "typer",
                                                                                   "pandas", "dask", "rich")}


def test_the_core_does_no_io_and_does_not_know_the_pipeline():
    for name, path in MODULES.items():
        if not name.startswith("mmsph_core"):
            continue
        bad = {m for m in _imports(name, path, top_level_only=False) if not m.startswith("mmsph_core")}
        assert not bad, f"{name} imports {sorted(bad)}: the core is numpy/scipy (numba) only"


def _import_graph(modules: dict[str, Path], type_checking: bool = True) -> dict[str, set[str]]:
    """``{module: modules of ``modules`` it imports}``, imports inside functions included,
    and those under ``if TYPE_CHECKING:`` too (``type_checking``: a type-only import is a
    dependency all the same: the two modules cannot be understood apart)."""
    graph = {name: {m for m in _imported_names(name, path, modules, False, type_checking=type_checking)
                    if m in modules and m != name}
             for name, path in modules.items()}
    # a package's __init__ importing its own submodules is the usual re-export, not a cycle
    for name in graph:
        graph[name] = {m for m in graph[name] if not m.startswith(name + ".")}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted:
    every import cycle lies inside one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _describe(graph: dict[str, set[str]], cycles: list[list[str]]) -> str:
    return "; ".join(", ".join(f"{a} -> {b}" for a in c for b in sorted(graph[a]) if b in c)
                     for c in cycles)


def test_imports_have_no_cycles_counting_imports_inside_functions_and_type_only_ones():
    graph = _import_graph(MODULES)
    # the registry imports the built-in scenes by name (importlib), not by an import statement
    from pipeline.registry import BUILTIN
    graph["pipeline.registry"] |= {f"pipeline.scenes.{name}" for name in BUILTIN}
    cycles = _cycles(graph)
    assert not cycles, "import cycles: " + _describe(graph, cycles)


def test_the_cycle_check_finds_a_cycle_through_a_function_and_a_type_only_import(tmp_path):
    """The check above can fail: ``a`` imports ``b`` at module level and ``b`` imports
    ``a`` inside a function; ``c`` and ``d`` import each other only under
    ``if TYPE_CHECKING:`` (a cycle of type-only imports: the check counts it; without
    type-only imports, only the ``else:`` runs), and the package's __init__ re-exports."""
    files = {
        "__init__.py": "from . import a, b, c, d\n",
        "a.py": "from pkg import b\n",
        "b.py": "def f():\n    from .a import x\n    return x\n",
        "c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import d\n"
                "else:\n    import json\n",
        "d.py": "import typing\nif typing.TYPE_CHECKING:\n    from pkg.c import y\n",
        "e.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    pass\nelse:\n"
                "    import pkg.f\n",
        "f.py": "def g():\n    import pkg.e\n",
    }
    (tmp_path / "pkg").mkdir()
    for name, text in files.items():
        (tmp_path / "pkg" / name).write_text(text)
    modules = {("pkg" if n == "__init__.py" else "pkg." + n[:-3]): tmp_path / "pkg" / n for n in files}
    graph = _import_graph(modules)
    assert graph["pkg"] == set() and graph["pkg.c"] == {"pkg", "pkg.d"} and graph["pkg.d"] == {"pkg.c"}
    assert _cycles(graph) == [["pkg.a", "pkg.b"], ["pkg.c", "pkg.d"], ["pkg.e", "pkg.f"]]
    assert _describe(graph, _cycles(graph)) == ("pkg.a -> pkg.b, pkg.b -> pkg.a; pkg.c -> pkg.d, pkg.d -> pkg.c; "
                                                "pkg.e -> pkg.f, pkg.f -> pkg.e")
    run_time = _import_graph(modules, type_checking=False)  # what runs: the type-only imports do not
    assert run_time["pkg.c"] == run_time["pkg.d"] == set()
    assert _cycles(run_time) == [["pkg.a", "pkg.b"], ["pkg.e", "pkg.f"]]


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


MAX_LINES = 450


def test_every_module_is_short_and_opens_with_its_role():
    lines = {str(path.relative_to(ROOT)): len(path.read_text().splitlines()) for path in MODULES.values()}
    too_long = {rel: n for rel, n in lines.items() if n > MAX_LINES}
    assert not too_long, f"over {MAX_LINES} lines (split by role): {too_long}"
    silent = [name for name, path in MODULES.items()
              if not (ast.get_docstring(ast.parse(path.read_text())) or "").strip()]
    assert not silent, f"modules without an opening docstring naming their role: {silent}"


def test_no_two_classes_of_ours_share_a_name():
    """One name, one class (a sweep point is not a scene's case)."""
    where: dict[str, list[str]] = {}
    for name, path in MODULES.items():
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef):
                where.setdefault(node.name, []).append(name)
    assert not {k: v for k, v in where.items() if len(v) > 1}


def _names_used(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return ({n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
            | {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
            | {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names})


def test_the_executors_only_compute_and_the_runner_alone_stores_cases():
    """The executors know nothing of the run folder, the summary or progress; the runner
    is the one caller of the folder's ``store`` (the atomic write of a case file), and no
    module keeps a cache at module level (the scene caches are the executors')."""
    folder = {"pipeline.store", "pipeline.folders", "pipeline.summary", "pipeline.runner", "pipeline.spec"}
    for executor in ("pipeline.executors", "pipeline.worker"):
        assert not _imports(executor, MODULES[executor], False) & folder
        storing = {"store", "stored", "write_atomic", "case_path", "summary_part", "RunFolder"}
        assert not _names_used(MODULES[executor]) & storing, executor
    callers = {name for name, path in MODULES.items() if _calls_method(path, "store")}
    assert callers == {"pipeline.runner"}, callers


def _calls_method(path: Path, name: str) -> bool:
    """Whether the module calls ``x.<name>(...)``."""
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == name
               for n in ast.walk(ast.parse(path.read_text())))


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
    """``x == "mado"``, ``x in ("fd", "ido")`` and the like, and dict literals keyed by a
    method's name (``{"mado": 0.7}``: a method fact kept outside the registry), for the
    registered names."""
    names = set(METHODS)
    tree = ast.parse(path.read_text())
    hits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            keys = {k.value for k in node.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)}
            if names & keys:
                hits.append(f"{path.name}:{node.lineno}: a dict keyed by method names {sorted(names & keys)}")
            continue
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


# where method names are the data itself: the registry registers them, and the
# least-squares samplings accept two of them as aliases (fit(..., "mado") is value+gradient)
NAMES_ALLOWED = {"mmsph_core.methods": "the registry", "mmsph_core.lsq.sampling": "the sampling aliases"}


def test_no_method_name_chains_in_the_core_or_the_pipeline():
    """What a method is (lattice, moments, targets, order, its default support, its cost)
    is asked of the registry, in the core as in the pipeline."""
    hits = []
    for name, path in MODULES.items():
        if name not in NAMES_ALLOWED:
            hits += _method_comparisons(path)
    assert not hits, "\n".join(hits)


def test_the_check_finds_a_method_chain(tmp_path):
    """The check above can fail."""
    bad = tmp_path / "bad.py"
    bad.write_text('DEFAULT_H = {"mado": 0.7, "x": 1}\n'
                   'def f(case, m, rows):\n    return (case["method"] in ("fd", "ido") or m != "mado" or m == "x"'
                   ' or "lsq" in rows or {"a": 1})\n')
    hits = _method_comparisons(bad)
    assert len(hits) == 3, hits


def test_the_benchmarks_build_through_the_method_registry():
    """No benchmark module imports a builder (fit, sph_operators, ...) past get_method(...).build."""
    import ast
    from pathlib import Path

    import pipeline.bench
    builders = {"fit", "sph_operators", "fd_operators", "ido_operators"}
    for path in Path(pipeline.bench.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mmsph_core"):
                assert not builders & {a.name for a in node.names}, f"{path.name}:{node.lineno}"
            assert not (isinstance(node, ast.Attribute) and node.attr in builders), f"{path.name}:{node.lineno}"


# ------------------------------------------------------------------ functions that read
MAX_FUNCTION_LINES = 80
MAX_PARAMETERS = 8
#: the comment a compiled kernel carries on the line above its decorator to be exempt
EXEMPT = "# limits: compiled kernel"


def _is_compiled(node: ast.FunctionDef) -> bool:
    """Decorated by numba (``@njit``, ``@numba.njit(...)``, ``@jit``)."""
    for d in node.decorator_list:
        f = d.func if isinstance(d, ast.Call) else d
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if name in ("njit", "jit"):
            return True
    return False


def _function_limits(path: Path) -> list[str]:
    """Functions over :data:`MAX_FUNCTION_LINES` lines (the docstring not counted) or with
    more than :data:`MAX_PARAMETERS` parameters (``self``/``cls`` not counted), except
    compiled kernels that say why on the line above their first decorator (``# limits:
    compiled kernel, <reason>``); a comment on a function that is not compiled does not count."""
    lines = path.read_text().splitlines()
    hits = []
    for node in ast.walk(ast.parse("\n".join(lines))):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        a = node.args
        n_par = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + bool(a.vararg) + bool(a.kwarg)
        if (a.posonlyargs + a.args) and (a.posonlyargs + a.args)[0].arg in ("self", "cls"):
            n_par -= 1
        n_lines = node.end_lineno - node.lineno + 1
        doc = node.body[0] if node.body else None
        if isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant) and isinstance(doc.value.value, str):
            n_lines -= doc.end_lineno - doc.lineno + 1
        if n_lines <= MAX_FUNCTION_LINES and n_par <= MAX_PARAMETERS:
            continue
        first = min([d.lineno for d in node.decorator_list] + [node.lineno])
        above = lines[first - 2].strip() if first >= 2 else ""
        if _is_compiled(node) and above.startswith(EXEMPT) and len(above) > len(EXEMPT) + 5:
            continue
        hits.append(f"{path.name}:{node.lineno} {node.name}: {n_lines} lines, {n_par} parameters")
    return hits


def test_every_function_reads_short_with_few_parameters():
    hits = [h for path in MODULES.values() for h in _function_limits(path)]
    assert not hits, (f"over {MAX_FUNCTION_LINES} lines or {MAX_PARAMETERS} parameters (group the parameters "
                      f"in an object, split by role): " + "; ".join(hits))


def test_the_function_check_finds_long_and_wide_functions(tmp_path):
    """The check above can fail: a long function, a wide one, a wide compiled kernel without
    its reason, a wide ordinary function that pretends to be exempt; not a method whose
    ``self`` makes the ninth, nor a compiled kernel that says why, nor a long docstring."""
    body = "\n".join(f"    x{i} = {i}" for i in range(81))
    nine = ", ".join(f"a{i}" for i in range(9))
    eight = ", ".join(f"a{i}" for i in range(8))
    doc = "\n".join(["    \"\"\""] + ["    words"] * 100 + ["    \"\"\""])
    (tmp_path / "bad.py").write_text(
        f"def long():\n{body}\n\n"
        f"def wide({nine}):\n    pass\n\n"
        f"@njit(cache=True)\ndef kernel({nine}):\n    pass\n\n"
        f"{EXEMPT}, flat arrays for numba\ndef pretends({nine}):\n    pass\n\n"
        f"class C:\n    def method(self, {eight}):\n        pass\n\n"
        f"{EXEMPT}, numba takes flat arrays\n@numba.njit\ndef ok_kernel({nine}):\n    pass\n\n"
        f"def documented():\n{doc}\n    return 1\n")
    hits = _function_limits(tmp_path / "bad.py")
    assert [h.split(":")[1].split()[1] for h in hits] == ["long", "wide", "kernel", "pretends"], hits


# ------------------------------------------------------------------ no call-backs into a model
#: modules whose objects a model hands things to, or that the time loop applies: none of
#: them may hold or call a model (a regulariser maps a cloud and a state; an operator is
#: built from points and settings)
NO_MODEL = ("mmsph_core.convection.regularise", "mmsph_core.convection.shifting", "mmsph_core.convection.cloud",
            "mmsph_core.convection.transport", "mmsph_core.convection.rhs", "mmsph_core.stabilise",
            "mmsph_core.operator", "mmsph_core.integrators", "mmsph_core.linsolve")
MODEL_MODULES = ("mmsph_core.convection.base", "mmsph_core.convection.particles", "mmsph_core.convection.grid_model")


def _model_references(path: Path, name: str) -> list[str]:
    """Where a module names a model: a parameter, variable or attribute called ``model``, or
    an import of a module that defines the models."""
    tree = ast.parse(path.read_text())
    hits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.arg) and node.arg == "model":
            hits.append(f"{path.name}:{node.lineno}: parameter 'model'")
        elif isinstance(node, ast.Name) and node.id == "model":
            hits.append(f"{path.name}:{node.lineno}: name 'model'")
        elif isinstance(node, ast.Attribute) and node.attr == "model":
            hits.append(f"{path.name}:{node.lineno}: attribute '.model'")
    for m in _imported_names(name, path, MODULES, top_level_only=False):
        if m in MODEL_MODULES or m.endswith(("ParticleModel", "GridModel", "ConvectionModel")):
            hits.append(f"{path.name}: imports {m}")
    return hits


def test_no_regulariser_operator_or_cloud_calls_back_into_a_model():
    hits = [h for name in NO_MODEL for h in _model_references(MODULES[name], name)]
    assert not hits, "\n".join(hits)


def test_the_model_check_finds_a_call_back(tmp_path):
    """The check above can fail: a regulariser that is handed the model, and an operator
    that keeps one."""
    bad = tmp_path / "bad.py"
    bad.write_text("class Reset:\n    def apply(self, model, t, y):\n        return model.positions(t)\n\n"
                   "class Op:\n    def __init__(self, owner):\n        self.model = owner\n")
    hits = sorted(_model_references(bad, "bad"))
    assert hits == ["bad.py:2: parameter 'model'", "bad.py:3: name 'model'", "bad.py:7: attribute '.model'"], hits


# ------------------------------------------------------------------ the tests mirror the modules
TESTS = ROOT / "tests"
#: folder of tests/ -> the package whose modules its test files name
MIRRORS = {"core": "mmsph_core", "pipeline": "pipeline"}


def _misplaced_tests(tests: Path, root: Path) -> list[str]:
    """Files of ``tests/core`` and ``tests/pipeline`` that name no module: ``test_<m>.py`` in
    folder ``F`` must name ``<package>/F/<m>.py``, or the package ``<package>/F`` itself when
    ``<m>`` is its name (an ``__init__.py`` with behaviour of its own); nothing else but
    ``conftest.py`` lives there (helpers two test files share go to ``tests/support``)."""
    hits = []
    for folder, package in MIRRORS.items():
        for path in sorted((tests / folder).rglob("*.py")):
            rel = path.relative_to(tests / folder)
            shown = path.relative_to(tests).as_posix()
            if path.name == "conftest.py":
                continue
            if not path.name.startswith("test_"):
                hits.append(f"{shown}: not a test file (a helper goes to tests/support)")
                continue
            name = path.stem[len("test_"):]
            where = root / package / rel.parent
            is_module = (where / f"{name}.py").is_file()
            is_package = name == where.name and (where / "__init__.py").is_file()
            if not (is_module or is_package):
                hits.append(f"{shown}: no module {(Path(package) / rel.parent / name).as_posix()}.py")
    return hits + _module_tests_at_the_top(tests, root)


def _module_tests_at_the_top(tests: Path, root: Path) -> list[str]:
    """Test files at the top of ``tests/`` named for a module or package of ours: a test of
    the whole is named for what it tests, a test of a module goes to its mirrored place."""
    names: dict[str, str] = {}
    for package in MIRRORS.values():
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            names.setdefault(parts[-1], "/".join(parts))
    folder = {package: f for f, package in MIRRORS.items()}
    hits = []
    for path in sorted(tests.glob("test_*.py")):
        module = names.get(path.stem[len("test_"):])
        if module:
            hits.append(f"{path.name}: names {module}, so it goes under tests/{folder[module.split('/')[0]]}")
    return hits


def test_every_test_file_of_core_and_pipeline_names_its_module():
    hits = _misplaced_tests(TESTS, ROOT)
    assert not hits, "\n".join(hits)


def test_the_mirror_check_finds_a_test_file_that_names_no_module(tmp_path):
    """The check above can fail: a misspelt module, a module of another folder, a package's
    test outside its folder, a helper among the tests, and a module's test at the top; not a
    module's test, a package's in its folder, a conftest, or a test of the whole at the top."""
    for rel in ("mmsph_core/__init__.py", "mmsph_core/basis.py", "mmsph_core/lsq/__init__.py",
                "mmsph_core/lsq/driver.py", "pipeline/__init__.py", "pipeline/cli.py", "pipeline/plots/__init__.py",
                "pipeline/plots/common.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text('"""x"""\n')
    for rel in ("core/test_basis.py", "core/test_bases.py", "core/lsq/test_driver.py", "core/lsq/test_lsq.py",
                "core/test_driver.py", "core/helpers.py", "pipeline/test_cli.py", "pipeline/test_plots.py",
                "pipeline/plots/test_plots.py", "pipeline/plots/test_common.py", "pipeline/plots/conftest.py",
                "test_readme.py", "test_driver.py", "test_plots.py", "conftest.py"):
        (tmp_path / "tests" / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "tests" / rel).write_text("def test_x():\n    pass\n")
    assert _misplaced_tests(tmp_path / "tests", tmp_path) == [
        "core/helpers.py: not a test file (a helper goes to tests/support)",
        "core/test_bases.py: no module mmsph_core/bases.py",
        "core/test_driver.py: no module mmsph_core/driver.py",
        "pipeline/test_plots.py: no module pipeline/plots.py",
        "test_driver.py: names mmsph_core/lsq/driver, so it goes under tests/core",
        "test_plots.py: names pipeline/plots, so it goes under tests/pipeline"]


def _test_file_imports(tests: Path) -> list[str]:
    """Imports, by any file under ``tests/`` (test files, conftest files, support modules, at
    module level or inside a function), of a test file or a conftest: a module ``test_*`` or
    ``conftest`` on any package path. What test files share is a module of ``tests/support``."""
    hits = []
    for path in sorted(tests.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = "." * node.level + (node.module or "")
                names = [base] + [base + ("" if base.endswith(".") else ".") + a.name for a in node.names]
            else:
                continue
            bad = [n for n in names if any(p.startswith("test_") or p == "conftest" for p in n.split("."))]
            if bad:
                hits.append(f"{path.relative_to(tests).as_posix()}:{node.lineno}: imports {bad[0]}")
    return hits


def test_no_test_file_imports_another_test_file():
    hits = _test_file_imports(TESTS)
    assert not hits, "\n".join(hits)


def test_the_import_check_finds_a_test_file_imported(tmp_path):
    """The check above can fail: a helper taken from another test file (at module level, in
    a function, from a package, relative), and the conftest imported by name; not a support
    module, nor a library's ``testing`` module."""
    files = {
        "core/test_a.py": "from test_b import helper\nimport numpy.testing\n",
        "core/test_b.py": "def helper():\n    from conftest import TOY_SPEC\n    return TOY_SPEC\n",
        "pipeline/test_c.py": "from tests.core import test_a\nfrom support.toy import TOY_SPEC\n",
        "pipeline/test_d.py": "from . import test_c\nfrom typer.testing import CliRunner\n",
        "support/x.py": "import support.toy\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    assert _test_file_imports(tmp_path) == ["core/test_a.py:1: imports test_b", "core/test_b.py:2: imports conftest",
                                            "pipeline/test_c.py:1: imports tests.core.test_a",
                                            "pipeline/test_d.py:1: imports .test_c"]
