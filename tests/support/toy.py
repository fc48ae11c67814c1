"""The toy scene's spec and what runs it from outside: the spec text, its failing value, the log
of computed cases, and the environment of an ``mmx`` subprocess that sees the toy scene.

The toy scene itself (err_u = b * a**-2 or b * a**-3) is registered by ``tests/conftest.py``,
on import: pytest's own import of that file registers it in this process, and a subprocess
imports the same file through ``MMX_EXTRA_SCENES=<tests/conftest.py>`` (:func:`mmx_env`), with
the checkout (for the packages) and ``tests/`` (for this package) on its ``PYTHONPATH``.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent
"""The ``tests/`` folder."""
ROOT = TESTS.parent
"""The checkout."""
TOY_SCENE_FILE = TESTS / "conftest.py"
"""The module that registers the toy scene (``MMX_EXTRA_SCENES`` of a subprocess)."""

FAILING_A = 13
"""The toy scene raises for this value of ``a``."""

TOY_SPEC = """\
name = "toyrun"
scene = "toy"
description = "toy sweep"
[sweep]
method = ["plus", "times"]
a = [1, 2, 4, 8]
[params]
b = 0.5
"""

OTHER = TOY_SPEC.replace('name = "toyrun"', 'name = "other"')
"""Another spec of the toy scene (the same cases under another name)."""


def logged_cases(log: Path) -> list[dict]:
    if not log.exists():
        return []
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


def mmx_env(**extra: str) -> dict[str, str]:
    """Environment for an ``mmx`` subprocess that sees the toy scene."""
    env = dict(os.environ)
    env["MMX_EXTRA_SCENES"] = str(TOY_SCENE_FILE)
    paths = os.pathsep.join([str(ROOT), str(TESTS)])  # the packages; support/, which conftest.py imports
    env["PYTHONPATH"] = paths + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(extra)
    return env


MMX_CMD = [sys.executable, "-m", "pipeline.cli"]
