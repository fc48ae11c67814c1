"""One value of a spec checked against the parameter it is for, and the spec's error.

:func:`coerce` type-checks, converts and checks a value (``int`` where a ``float`` is
declared becomes a float, booleans are never numbers, lists item by item), and says what
is allowed in a :class:`SpecError` naming the file and the key; :func:`written` writes a
value as a spec does (TOML's ``true``/``false``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from pipeline.scene import Param, Scene
from pipeline.spec_hints import choice_hint

__all__ = ["SpecError", "coerce", "written", "short", "first_duplicate", "copy_value"]

_INT64 = (-(2**63), 2**63 - 1)


class SpecError(Exception):
    """A bad spec: one paragraph naming the file, the key and what is allowed."""

    def __init__(self, message: str, *, path: str | Path | None = None, key: str | None = None):
        self.path = str(path) if path is not None else None
        self.key = key
        self.reason = message
        where = f"spec {self.path}" if self.path else "spec"
        what = f"key '{key}': " if key else ""
        super().__init__(f"invalid {where}: {what}{message}")


def written(v: Any) -> str:
    """A value as a spec writes it: booleans ``true``/``false`` (TOML), lists and tables
    of such values alike, the rest by ``repr``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(written(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {written(x)}" for k, x in v.items()) + "}"
    return repr(v)


def short(v: Any, limit: int = 60) -> str:
    r = written(v)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def copy_value(v: Any) -> Any:
    return list(v) if isinstance(v, (list, tuple)) else v


def first_duplicate(values: list) -> Any:
    seen = []
    for v in values:
        # 1 and 1.0 are the same coordinate; True and 1 never reach here (types checked)
        if any(type(v) is type(s) and v == s for s in seen):
            return v
        seen.append(v)
    return None


def _type_ok(value: Any, types: tuple[type, ...]) -> Any:
    """Return the value converted to one of ``types``, or raise ``TypeError``."""
    if isinstance(value, bool):
        if bool in types:
            return value
        raise TypeError
    if isinstance(value, int):
        if int in types:
            if not _INT64[0] <= value <= _INT64[1]:
                raise OverflowError("is outside the 64-bit integer range")
            return value
        if float in types:
            return float(value)
        raise TypeError
    if isinstance(value, float):
        if float in types:
            if not math.isfinite(value):
                raise OverflowError("is not a finite number")
            return value
        raise TypeError
    if isinstance(value, str):
        if str in types:
            return value
        raise TypeError
    raise TypeError


def coerce(p: Param, value: Any, key: str, path: str | None, scene: Scene | None = None) -> Any:
    """Type-check, convert and check one value of parameter ``p`` (of ``scene``, whose
    hints a value that is not a choice gets)."""
    allowed = p.allowed()
    doc = f" ({p.doc})" if p.doc else ""

    def err(msg: str, hint: str = "") -> SpecError:
        return SpecError(f"{msg}; allowed: {allowed}{doc}.{hint}" if hint else
                         f"{msg}; allowed: {allowed}{doc}", path=path, key=key)

    if list in p.types and isinstance(value, list):
        item_types = p.item_type if isinstance(p.item_type, tuple) else (
            (p.item_type,) if p.item_type else (int, float, str, bool))
        out = []
        for i, item in enumerate(value):
            try:
                item = _type_ok(item, item_types)
            except OverflowError as e:
                raise err(f"item {i} ({short(item)}) {e}") from None
            except TypeError:
                raise err(f"item {i} ({short(item)}) has the wrong type") from None
            if p.choices is not None and item not in p.choices:
                raise err(f"item {short(item)} is not a known choice", choice_hint(scene, p, item))
            out.append(item)
        if first_duplicate(out) is not None:
            raise err(f"item {short(first_duplicate(out))} is listed twice")
        value = out
    else:
        if list in p.types and len(p.types) == 1:
            raise err(f"got {short(value)}, which is not a list")
        try:
            value = _type_ok(value, tuple(t for t in p.types if t is not list))
        except OverflowError as e:
            raise err(f"value {short(value)} {e}") from None
        except TypeError:
            raise err(f"got {short(value)} ({_toml_type(value)})") from None
        if p.choices is not None and value not in p.choices:
            raise err(f"unknown choice {short(value)}", choice_hint(scene, p, value))
    if p.check is not None:
        try:
            problem = p.check(value)
        except Exception as e:  # a scene check must not crash the loader
            problem = f"the check failed ({type(e).__name__}: {e})"
        if problem:
            raise err(f"value {short(value)} is not allowed: {problem}")
    return value


def _toml_type(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a table"
    return f"a TOML {type(v).__name__}"
