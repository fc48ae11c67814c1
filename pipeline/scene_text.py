"""The text of ``mmx scenes``: scenes and their parameters in plain text, values spelled as TOML.

:func:`scene_help` lists every parameter of a scene with its default as a TOML value
(:func:`toml_value`), what it accepts and its description; docstrings lose their
reStructuredText markup on the way (:func:`plain_text`).
"""
from __future__ import annotations

import json
import math
import re
import sys

from pipeline.scene import _type_word, _type_words

__all__ = ["toml_value", "plain_text", "scene_summary", "scene_help"]


def toml_value(value) -> str:
    """``value`` spelled as in a TOML spec: ``true``/``false``, strings in double quotes,
    lists in brackets, floats as TOML reads them back (``1e-05``, ``inf``, ``nan``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest round-trip form: 0.00025, 100000.0, 1e-05, 1e+20
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return str(value)


_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`(?:([^`<]*?)\s*<[^`>]*>|~?(?:[\w.]*\.)?([^`]*))`")


def plain_text(text: str) -> str:
    """Docstring text without reStructuredText markup: ``code`` -> code,
    :func:`~pkg.name` -> name, `x` -> x."""
    text = _ROLE.sub(lambda m: m.group(1) if m.group(1) is not None else m.group(2), text)
    text = re.sub(r"``([^`]*)``", r"\1", text)
    return re.sub(r"`([^`]*)`", r"\1", text)


def _toml_quotes(text: str) -> str:
    """Single-quoted words of a description ('poly:D', 'layer') in TOML's double quotes;
    an apostrophe (the method's default) stays."""
    return re.sub(r"(?<!\w)'([^'\s]+)'(?!\w)", r'"\1"', text)


def _accepts(p) -> str:
    """What parameter ``p`` accepts, with choices spelled as TOML values."""
    if list in p.types:
        text = "a list of " + (_type_words(p.item_type) if p.item_type else "values")
        if p.choices:
            text += " from " + ", ".join(toml_value(c) for c in p.choices)
    elif p.choices:
        text = "one of " + ", ".join(toml_value(c) for c in p.choices)
    else:
        text = _type_word(p.types)
    extra = _toml_quotes(getattr(p.check, "allowed", "") if p.check else "")
    if not extra:
        return text
    # "an integer >= 2", "a number in [0.0, 0.5]", but "a string: "sinsin" or "poly:D""
    glue = " " if re.match(r"[<>=]|in [\[(]", extra) else ": "
    return f"{text}{glue}{extra}"


def scene_summary(name: str, scene) -> str:
    """First line of a scene's docstring (or its module's), as plain text."""
    doc = (type(scene).__doc__ or sys.modules[type(scene).__module__].__doc__ or "").strip()
    first = plain_text(doc.splitlines()[0]) if doc else ""
    return re.sub(rf"^Scene {re.escape(name)}:\s*", "", first)


def scene_help(name: str, scene) -> str:
    """The text of ``mmx scenes NAME``: every parameter, its default as a TOML value, what
    it accepts and its description."""
    lines = [f"{name}: {scene_summary(name, scene)}",
             "Parameters (a key goes under [params] with one value, or under [sweep] with a "
             "list of values); defaults as TOML values:"]
    for p in scene.params.values():
        head = f"{p.name} (required)" if p.required else f"{p.name} = {toml_value(p.default)}"
        if not p.sweepable:
            head += "   (not sweepable: [params] only)"
        doc = _toml_quotes(plain_text(p.doc))
        lines.append(f"  {head}")
        lines.append(f"      {doc + '; ' if doc else ''}{_accepts(p)}")
    return "\n".join(lines)
