"""What a spec's error says about a value that is not one of a parameter's choices.

:func:`choice_hint` asks the scene first (:meth:`pipeline.scene.Scene.choice_hint`), then
knows the paper's Table-1 names (:data:`CHOICE_HINTS`: IDO-SPH is ``method = "mado"``
with ``moving = true``, ...), then offers a did-you-mean (another spelling of a choice,
or a close one). Used by :mod:`pipeline.spec`.
"""
from __future__ import annotations

import difflib
import re
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from pipeline.scene import Param, Scene

__all__ = ["CHOICE_HINTS", "TABLE1", "choice_hint"]

# Table 1 of the paper names methods by grid/cloud and motion; mmx names the operator and
# makes the motion a parameter. (parameter, the value with case, '-', '_' and spaces
# ignored (a regular expression), what to write instead); the text of a scene's own
# Scene.choice_hint comes first.
CHOICE_HINTS: tuple[tuple[str, str, str], ...] = (
    ("method", r"idosph", 'IDO-SPH is method = "mado" with moving = true'),
    ("method", r"lsqsph", 'LSQ-SPH is method = "lsq" with moving = true'),
    ("method", r"lsqfd", 'LSQ-FD is method = "lsq" with moving = false'),
    ("method", r"(lsq|leastsquares)ido", 'MADO, the least-squares IDO, is method = "mado" with moving = false'),
    ("method", r"(classic|naive)sph", 'classic SPH is method = "sph"'),
)
TABLE1 = ('Table 1 in mmx: FD = "fd" and IDO = "ido" (regular grid); LSQ-FD = "lsq" and '
          'MADO = "mado" on a fixed cloud (moving = false); LSQ-SPH = "lsq" and IDO-SPH = '
          '"mado" on moving particles (moving = true); classic SPH = "sph"')


def _normalised(value: Any) -> str:
    return re.sub(r"[\s_\-]", "", str(value)).lower()


def choice_hint(scene: Scene | None, p: Param, value: Any) -> str:
    """What to say about ``value``, not one of ``p.choices``: the scene's own hint
    (:meth:`Scene.choice_hint`), else a Table-1 name (:data:`CHOICE_HINTS`), else a
    did-you-mean; "" if nothing fits."""
    own = getattr(scene, "choice_hint", None)
    text = own(p.name, value) if own is not None else None
    if text:
        return f" {text}."
    norm = _normalised(value)
    choices = [c for c in (p.choices or ()) if isinstance(c, str)]
    same = [c for c in choices if _normalised(c) == norm]  # 'MADO', 'Lsq'
    if same:
        return f" Did you mean {same[0]!r}?"
    for key, pattern, hint in CHOICE_HINTS:
        if key == p.name and re.fullmatch(pattern, norm):
            where = ""
            if scene is not None and "moving" not in scene.params:
                where = (f" (scene {scene.name!r} does not move its points: scene "
                         "'convection' does)")
            return f" {hint}{where}. {TABLE1}."
    close = difflib.get_close_matches(str(value), choices, n=1)
    return f" Did you mean {close[0]!r}?" if close else ""
