"""The points of a sweep and what identifies them: :class:`SweepPoint` and its stable id.

A sweep is the cartesian product of a spec's ``[sweep]`` lists
(:meth:`pipeline.spec.Spec.iter_cases`); each point of it is a :class:`SweepPoint`, whose
id (:func:`case_id`, a hash of the scene name and the resolved parameters) names its case
file. The storage (:mod:`pipeline.store`) records and compares these identities; it needs
nothing else of the spec.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Mapping

__all__ = ["SweepPoint", "case_id", "case_hash", "canonical_json"]


def canonical_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces) used for hashing."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def case_hash(scene: str, params: Mapping[str, Any]) -> str:
    """Full sha256 of the canonical JSON of ``{"scene": scene, "params": params}``."""
    payload = canonical_json({"scene": scene, "params": dict(params)})
    return hashlib.sha256(payload.encode()).hexdigest()


def case_id(scene: str, params: Mapping[str, Any]) -> str:
    """Stable short id of a case: the first 16 hex digits of :func:`case_hash`."""
    return case_hash(scene, params)[:16]


@dataclass(frozen=True)
class SweepPoint:
    """One point of the sweep.

    Attributes:
        id: stable short hash of scene name + resolved params (the case file name).
        index: position along each swept dimension, in spec order.
        coords: ``{swept key: value}`` in spec order.
        params: the full resolved parameter set (what ``Scene.run`` gets, as a
            :class:`pipeline.scene.Case`).
        scene: scene name.
    """

    id: str
    index: tuple[int, ...]
    coords: dict[str, Any]
    params: dict[str, Any]
    scene: str

    @property
    def hash(self) -> str:
        return case_hash(self.scene, self.params)

    def label(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.coords.items()) or "(single case)"
