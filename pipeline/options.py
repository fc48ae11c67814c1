"""Typed parts of a scene: options declared with the part that uses them.

A scene's case (:class:`pipeline.scene.Case`) is a flat mapping of parameter values. A
:class:`Part` is a frozen dataclass whose fields are some of those parameters, declared
where they are used: each field is an :func:`option` (its default, check, choices, units
and doc), and the part turns its values into what the core needs (a flow, a regulariser,
an integrator). A scene lists its parts; its parameter table is generated from them
(:func:`params_of`), and a case is turned into typed parts once (:meth:`Part.of`), each
validating itself (:meth:`Part.problem`). One default per option, in one place.

Example::

    @dataclass(frozen=True)
    class FlowOptions(Part):
        peclet: float = option(100.0, check=at_least(0), doc="velocity amplitude U")
        period: float = option(0.0, check=at_least(0), doc="reversing period; 0 = steady")

        def flow(self) -> Flow:
            return Flow(self.peclet, self.period)

    class Convection(Scene):
        params = params_of(FlowOptions, ...)
"""
from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Mapping

from pipeline.scene import REQUIRED, Param, param_table

__all__ = ["option", "from_param", "Part", "params_of"]

_META = "mmx_param"


def _field(param: Param) -> Any:
    """A dataclass field carrying ``param`` (a list default becomes a tuple: parts are frozen)."""
    meta = {_META: param}
    if param.default is REQUIRED:
        return field(metadata=meta)
    if isinstance(param.default, list):
        value = tuple(param.default)
        return field(default_factory=lambda: value, metadata=meta)
    return field(default=param.default, metadata=meta)


def option(default: Any = REQUIRED, *, doc: str, check: Callable[[Any], str | None] | None = None,
           choices: tuple | None = None, units: str = "", sweepable: bool = True,
           item_type: type | tuple[type, ...] | None = None, type: type | tuple[type, ...] | None = None) -> Any:
    """A field of a :class:`Part`: one option of a scene (see :class:`pipeline.scene.Param`
    for the meaning of each argument). ``type`` defaults to the field's annotation."""
    return _field(Param("", type or object, default=default, check=check, choices=choices, sweepable=sweepable,
                        doc=doc, item_type=item_type, units=units))


def from_param(param: Param, **changes) -> Any:
    """A field of a :class:`Part` made from an existing parameter (e.g. one every scene
    shares, :data:`pipeline.params.SHARED`), with ``changes`` where this part differs."""
    return _field(dataclasses.replace(param, name="", **changes))


_SIMPLE = {"int": int, "float": float, "str": str, "bool": bool, "list": list}


def _annotation_type(part: type, f: dataclasses.Field) -> type | tuple[type, ...]:
    """The Param type of a field from its annotation: ``int``, ``float``, ``str``, ``bool``,
    a union of them, or ``tuple[...]``/``list[...]`` for a list option."""
    hint = typing.get_type_hints(part)[f.name]
    origin = typing.get_origin(hint)
    if origin in (tuple, list):
        return list
    if origin in (typing.Union, types.UnionType):
        return tuple(typing.get_args(hint))
    if isinstance(hint, type):
        return hint
    raise TypeError(f"{part.__name__}.{f.name}: give option(type=...) for the annotation {hint!r}")


@dataclass(frozen=True)
class Part:
    """Base of a scene's typed parts (subclass as a frozen dataclass of :func:`option` fields)."""

    @classmethod
    def options(cls) -> tuple[Param, ...]:
        """The part's options as parameters, in field order."""
        out = []
        for f in fields(cls):
            p = f.metadata.get(_META)
            if p is None:
                continue
            kind = p.type if p.type is not object else _annotation_type(cls, f)
            out.append(dataclasses.replace(p, name=f.name, type=kind))
        return tuple(out)

    @classmethod
    def of(cls, case: Mapping[str, Any]):
        """The part of a case: its options' values read once, typed (lists become tuples)."""
        values = {}
        for f in fields(cls):
            if _META in f.metadata:
                v = case[f.name]
                values[f.name] = tuple(v) if isinstance(v, list) else v
        return cls(**values)

    def problem(self) -> str | None:
        """Why this combination of (individually valid) values cannot run, or None."""
        return None


def params_of(*parts: type[Part], order: tuple[str, ...] = ()) -> dict[str, Param]:
    """A scene's parameter table from its parts: every option of every part, in ``order``
    where named there (the order of help and errors), the rest in part and field order;
    an option declared by two parts is an error."""
    found: dict[str, Param] = {}
    for part in parts:
        for p in part.options():
            if p.name in found:
                raise ValueError(f"option {p.name!r} is declared by two parts ({part.__name__} and another)")
            found[p.name] = p
    unknown = [k for k in order if k not in found]
    if unknown:
        raise ValueError(f"order names options no part declares: {unknown}")
    ordered = [found[k] for k in order] + [p for k, p in found.items() if k not in order]
    return param_table(*ordered)
