"""Central table of canonical variable names with CF-style metadata.

Variables shared by several scenes live here; a scene's own ``Scene.variables`` table is
looked up first (see :meth:`pipeline.scene.Scene.meta`). ``timing=True`` marks wall-clock
measurements, which ``mmx check`` never compares.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["VarMeta", "VARIABLES"]


@dataclass(frozen=True)
class VarMeta:
    """CF-style metadata of one output variable.

    Attributes:
        units: CF ``units`` string ("1" for dimensionless, "s" for seconds).
        long_name: CF ``long_name``.
        timing: wall-clock measurements; never compared by ``mmx check``.
    """

    units: str
    long_name: str
    timing: bool = False


VARIABLES: dict[str, VarMeta] = {
    "time_total": VarMeta("s", "wall time of the case, after the one-off compilation of the process "
                                 "(case attribute time_compile)", timing=True),
    "n_particles": VarMeta("1", "number of particles N"),
    "n_fallback": VarMeta("1", "particles whose support radius was enlarged"),
    "min_neighbors": VarMeta("1", "smallest neighbour count of a particle"),
    "max_cond": VarMeta("1", "largest condition number of a scaled least-squares system"),
    "fit_failed": VarMeta("1", "1 if the operator could not be built (a well-defined refusal of the fit); "
                               "its measures are then NaN"),
    "time": VarMeta("1", "simulation time"),
    "particle": VarMeta("1", "particle index"),
}
