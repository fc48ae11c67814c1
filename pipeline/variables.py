"""Central table of canonical variable names with CF-style metadata.

Variables shared by several scenes live here; a scene's own ``Scene.variables`` table is
looked up first (see :meth:`pipeline.scene.Scene.meta`). ``timing=True`` marks wall-clock
measurements, which ``mmx check`` never compares.
"""
from __future__ import annotations

from pipeline.scene import VarMeta

__all__ = ["VARIABLES", "error_variable"]

VARIABLES: dict[str, VarMeta] = {
    # timings (never compared)
    "time_total": VarMeta("s", "wall-clock time of the whole case", timing=True),
    "time_setup": VarMeta("s", "wall-clock time to build points and neighbourhoods", timing=True),
    "time_fit": VarMeta("s", "wall-clock time to fit the operators", timing=True),
    "time_apply": VarMeta("s", "wall-clock time to apply the operators", timing=True),
    # counts
    "n_particles": VarMeta("1", "number of particles N"),
    "n_fallback": VarMeta("1", "number of particles whose neighbourhood needed the fallback"),
    "n_neighbors_mean": VarMeta("1", "mean number of neighbours per particle"),
    # common coordinates
    "time": VarMeta("1", "simulation time"),
    "particle": VarMeta("1", "particle index"),
    "x": VarMeta("1", "particle x coordinate"),
    "y": VarMeta("1", "particle y coordinate"),
    "z": VarMeta("1", "particle z coordinate"),
}


def error_variable(target: str, what: str = "relative L2 error") -> tuple[str, VarMeta]:
    """``("err_<target>", VarMeta("1", "<what> of <target>"))`` -- the canonical error name."""
    return f"err_{target}", VarMeta("1", f"{what} of {target}")
