"""Examples of README.md that must work as written."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from pipeline.runner import run_sweep
from pipeline.spec import parse_spec

ROOT = Path(__file__).resolve().parent.parent

SMALL_FIG1A = """\
name = "fig1a"
scene = "derivatives"
description = "a small stand-in for experiments/fig1a.toml"
[sweep]
method = ["lsq", "mado"]
n = [10, 80]
[params]
targets = ["fxx"]
"""


def _readme_python_example() -> dict[str, str]:
    """The code spans of the README paragraph on opening a summary in Python."""
    text = (ROOT / "README.md").read_text()
    start = text.index("In Python, `xr.open_dataset(")
    paragraph = text[start:text.index("\n\n", start)]
    spans = re.findall(r"`([^`]+)`", paragraph)
    found = {
        "open": [s for s in spans if s.startswith("xr.open_dataset(")],
        "sel": [s for s in spans if s.startswith("ds.sel(")],
        "mmx": [s for s in spans if s.startswith("ds.mmx.sel(")],
        "import": [s for s in spans if s == "import pipeline"],
    }
    assert all(len(v) == 1 for v in found.values()), (found, paragraph)
    return {k: v[0] for k, v in found.items()}


def test_readme_xarray_example_runs_as_written(tmp_path):
    ex = _readme_python_example()
    # a real (small) derivatives summary where the README's path points, below tmp_path
    path = re.fullmatch(r'xr\.open_dataset\("([^"]+)"\)', ex["open"]).group(1)
    out = tmp_path / Path(path).parent
    run_sweep(parse_spec(SMALL_FIG1A), out)
    assert (tmp_path / path).is_file()
    # a fresh interpreter: in this one the tests have imported pipeline long ago
    program = "\n".join([
        "import xarray as xr",
        f"ds = {ex['open']}",
        "assert not hasattr(ds, 'mmx')  # the accessor comes from the import below",
        f"a = {ex['sel']}",
        ex["import"],
        f"b = {ex['mmx']}",
        "import xarray.testing",
        "xarray.testing.assert_identical(a, b)",
        "assert a['method'].item() == 'mado' and a['n'].item() == 80, a",
        "print(float(b['err_fxx']))",
    ])
    res = subprocess.run([sys.executable, "-c", program], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr
    assert 0 < float(res.stdout) < 1e-3


def _python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


# Every print(...) of an example that carries a comment states what it prints, and is
# held to it: "~x" within a factor FACTOR of x, "< x" below x, a bare number exactly
# (one claim per number printed, in order, up to an optional ": explanation"), "agree
# to about x relative" (two arrays printed: their largest relative difference within a
# factor FACTOR of x), and any other comment is the printed text itself.
FACTOR = 3.0
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
TAG = "@@line "


def _run_tagged(code: str, cwd: Path) -> dict[int, list[str]]:
    """Run an example; ``{source line: [what each print on that line wrote]}``."""
    prelude = ("import builtins as _b, io as _io, sys as _sys\n"
               "_print = _b.print\n"
               "def print(*args, **kw):\n"
               "    buf = _io.StringIO(); _print(*args, file=buf, end='')\n"
               f"    _print({TAG!r} + str(_sys._getframe(1).f_lineno - 6) + ' ' + buf.getvalue())\n"
               "_b.print = print\n")
    assert prelude.count("\n") == 6
    res = subprocess.run([sys.executable, "-c", prelude + code], cwd=cwd, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    out: dict[int, list[str]] = {}
    for line in res.stdout.splitlines():
        assert line.startswith(TAG), line
        number, _, text = line[len(TAG):].partition(" ")
        out.setdefault(int(number), []).append(text)
    return out


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(rf"(?<![\w.]){NUMBER}", text)]


def _check_claim(comment: str, printed: str) -> str | None:
    """None if ``printed`` is what ``comment`` says (see above), else why not."""
    m = re.fullmatch(rf"agree to about ({NUMBER}) relative", comment)
    if m:
        values = _numbers(printed)
        half = len(values) // 2
        got, want = np.array(values[:half]), np.array(values[half:])
        assert half and len(values) == 2 * half, printed
        rel = float(np.max(np.abs(got - want) / np.abs(want)))
        x = float(m.group(1))
        return None if x / FACTOR <= rel <= x * FACTOR else f"relative difference {rel:.2g}, not about {x:g}"
    claims = re.match(rf"((?:(?:~|<\s*)?{NUMBER}[\s,]*)+)(?::|$)", comment)
    if claims and comment[0] in "~<":
        tokens = re.findall(rf"(~|<\s*)?({NUMBER})", claims.group(1))
        values = _numbers(printed)
        if len(values) != len(tokens):
            return f"{len(tokens)} numbers claimed, {len(values)} printed"
        for (kind, x), v in zip(tokens, values):
            x = float(x)
            if kind == "~" and not (abs(x) / FACTOR <= abs(v) <= abs(x) * FACTOR):
                return f"{v:.3g} is not within a factor {FACTOR:g} of {x:g}"
            if kind.startswith("<") and not v < x:
                return f"{v:.3g} is not below {x:g}"
            if not kind and v != x:
                return f"{v!r} is not {x!r}"
        return None
    ok = comment == printed or comment.startswith(printed + ": ")
    return None if ok else f"prints {printed!r}"


def _commented_prints(code: str) -> list[tuple[int, str]]:
    """``(line number, comment)`` of every ``print(...)`` line with a trailing comment."""
    out = []
    for i, line in enumerate(code.splitlines(), start=1):
        m = re.match(r"\s*print\(.*\)\s+#\s*(.+)$", line)
        if m:
            out.append((i, m.group(1).strip()))
    return out


def test_readme_library_examples_print_what_their_comments_say(tmp_path):
    blocks = _python_blocks()
    assert len(blocks) >= 2
    checked = 0
    for k, code in enumerate(blocks):
        printed = _run_tagged(code, tmp_path)
        for line, comment in _commented_prints(code):
            (text,) = printed[line]
            why = _check_claim(comment, text)
            assert why is None, f"README example {k + 1}, line {line}: comment {comment!r}: {why}"
            checked += 1
        if k == 0:  # and the method registry's refusal, printed in a loop
            assert any(t.startswith("sph classic SPH gives only") for lines in printed.values() for t in lines)
    assert checked >= 7


def test_the_readme_claims_are_checked_strictly():
    """The rules above can fail: a number beyond its factor, a bound, a count, a literal,
    a relative agreement that is off."""
    assert _check_claim("~2e-5", "2.18e-05") is None and _check_claim("~2e-5", "7e-05") is not None
    assert _check_claim("~2e-5", "6e-06") is not None
    assert _check_claim("< 1e-11: wall values", "2.9e-13") is None
    assert _check_claim("< 1e-11: wall values", "1e-10") is not None
    assert _check_claim("~2e4 0: largest", "18483.9 0") is None
    assert _check_claim("~2e4 0: largest", "18483.9 2") is not None
    assert _check_claim("~4e-5 ~3e5", "lsq f_xx error 4.1e-05, max condition 3.2e+05") is None
    assert _check_claim("('f', 'fx', 'fy'): what it takes", "('f', 'fx', 'fy')") is None
    assert _check_claim("(1600, 4800) True", "(1600, 4800) False") is not None
    assert _check_claim("(1600, 4800) True", "(1600, 4800) Tru") is not None
    pair = "[-9.86955775 -4.93477981] [-9.8696044 -4.9348022]"  # 4.7e-6 relative
    assert _check_claim("agree to about 5e-6 relative", pair) is None
    assert _check_claim("agree to about 5e-7 relative", pair) is not None


def test_every_file_the_readmes_link_exists():
    for readme in (ROOT / "README.md", ROOT / "results" / "README.md"):
        links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme.read_text())
        assert links, readme
        missing = [link for link in links if not link.startswith("http") and not (readme.parent / link).exists()]
        assert not missing, (readme, missing)


#: how the documents name the integrators
INTEGRATOR_TITLES = {"esdirk3": "ESDIRK3(2)4L[2]SA", "esdirk4": "ESDIRK4(3)6L[2]SA", "bdf2": "BDF2",
                     "be": "backward Euler", "rk2": "Heun"}
DOCS = ("README.md", "docs/method.md", "results/README.md")


def _bullet(text: str, head: str) -> str:
    """The bullet of ``text`` that starts with ``head`` (up to the next bullet or blank line)."""
    start = text.index(head)
    ends = [i for i in (text.find("\n- ", start), text.find("\n\n", start)) if i > 0]
    return " ".join(text[start:min(ends, default=len(text))].split())


def test_the_documented_time_stepping_defaults_are_the_codes():
    """docs/method.md named ESDIRK3(2)4L[2]SA the default and the docs spoke of "the BDF2
    history" after the defaults had become ESDIRK4 with the automatic step (dt = 0) and
    ESDIRK3 with a given dt, one-step methods without a history."""
    from mmsph_core.integrators import INTEGRATORS
    from pipeline.registry import SCENES
    from pipeline.scene_text import toml_value
    from pipeline.scenes.convection_options import ConvectionCase

    scene = SCENES["convection"]
    params = scene.params
    default = {k: p.default for k, p in params.items()}

    def integrator_of(case):
        return ConvectionCase.of(scene.case(case)).steps.integrator_class.name

    auto, given = integrator_of(default), integrator_of(dict(default, dt=1e-3))
    assert default["dt"] == 0 and set(INTEGRATOR_TITLES) == set(INTEGRATORS)
    method = _bullet((ROOT / "docs/method.md").read_text(), "- **Time stepping.**")
    assert method.startswith(f"- **Time stepping.** {INTEGRATOR_TITLES[auto]} by default"), method
    assert f"with a given `dt`, {INTEGRATOR_TITLES[given]}" in method, method
    readme = _bullet((ROOT / "README.md").read_text(), "- **Time integration** (convection)")
    assert f"by default (`dt = 0`) the step is chosen per case: a whole number k of {INTEGRATOR_TITLES[auto]} steps" \
        in readme, readme
    assert f"A given `dt` keeps the fixed steps `≤ dt` with {INTEGRATOR_TITLES[given]}" in readme, readme
    for key in ("dt_tol", "remesh_sync", "integrator", "linear_solver"):
        for value in re.findall(rf"`(?:rtol = atol = )?{key} =\s+([^`]+)`", readme):
            want = params[key].default
            same = float(value) == want if isinstance(want, float) else value == toml_value(want)
            assert same, (key, value, want)
    for name in DOCS:
        text = " ".join((ROOT / name).read_text().split())
        for integ, title in INTEGRATOR_TITLES.items():
            if integ not in (auto, given):  # no other integrator is called the default
                assert f"{title} by default" not in text and f"{title} is the default" not in text, (name, title)
        if INTEGRATORS[auto].name != "bdf2":  # the defaults carry no history between steps
            assert "the BDF2 history" not in text.replace("The BDF2", "the BDF2"), name
    assert "the BDF2 history" not in SCENES["convection"].conventions
