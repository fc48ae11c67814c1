"""Examples of README.md that must work as written."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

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


def test_readme_library_examples_run_as_written(tmp_path):
    blocks = _python_blocks()
    assert len(blocks) >= 2
    for code in blocks:
        res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                             timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr
    # what the first example prints: the moments of mado, a small Laplacian error, and
    # classic SPH refusing a third derivative with its reason
    res = subprocess.run([sys.executable, "-c", blocks[0]], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines = res.stdout.splitlines()
    assert lines[0] == "('f', 'fx', 'fy')"
    assert 0 < float(lines[1]) < 1e-4
    assert any(line.startswith("sph classic SPH gives only") for line in lines)


def test_every_file_the_readmes_link_exists():
    for readme in (ROOT / "README.md", ROOT / "results" / "README.md"):
        links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme.read_text())
        assert links, readme
        missing = [link for link in links if not link.startswith("http") and not (readme.parent / link).exists()]
        assert not missing, (readme, missing)


def test_readme_off_cloud_example_agrees_with_the_exact_value(tmp_path):
    code = _python_blocks()[1]
    code += "\nassert np.allclose(op.apply('fxx', f), exact, rtol=1e-5), (op.apply('fxx', f), exact)\n"
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr
