"""A scene's default case, and a convection case and spec as the tests write them
(``_case(**kw)``: the defaults with ``kw``; ``_spec(extra)``: a parsed spec of n = 8)."""
from __future__ import annotations

from pipeline.registry import SCENES


def defaults(scene):
    return {k: p.default for k, p in SCENES[scene].params.items()}


def _spec(extra):
    """A convection spec of n = 8 with the ``[params]`` lines ``extra`` (parsed, checked)."""
    import pipeline.scenes  # noqa: F401  (registers the scenes)
    from pipeline.spec import parse_spec

    return parse_spec(f'name = "x"\nscene = "convection"\n[params]\nn = 8\n{extra}\n')


def _case(**kw):
    scene = SCENES["convection"]
    case = {k: p.default for k, p in scene.params.items()}
    case.update(kw)
    return case
