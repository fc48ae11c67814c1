"""Run folders: where a sweep writes by default, and whose results a folder holds.

A run folder belongs to one spec (:func:`check_out_dir`): a sweep into a folder whose
``summary.nc`` (or, without one, whose case files) come from a spec of another name or
scene is refused with :class:`FolderInUse` unless ``force=True``.
"""
from __future__ import annotations

from pathlib import Path

from pipeline.spec import Spec
from pipeline.store import SPEC_ATTR, OutputError

__all__ = ["default_out", "FolderInUse", "check_out_dir"]


def default_out(spec: Spec) -> Path:
    """Default run folder ``results/runs/<name>/`` (relative to the working directory)."""
    return Path("results") / "runs" / spec.name



class FolderInUse(OutputError):
    """The run folder holds the results of another spec (see :func:`check_out_dir`).

    Attributes: ``out_dir``, ``owner`` (the other spec's name, or its scene for case files
    that record no name), ``given`` (the spec that was to run there).
    """

    def __init__(self, out_dir: Path, owner: str, evidence: str, given: Spec, inside: Path | None = None):
        self.out_dir = Path(out_dir)
        self.owner = owner
        self.given = given
        where = f" ({given.path})" if given.path else ""
        if inside is not None:  # a folder inside another run folder
            super().__init__(
                f"{out_dir} is inside the run folder {inside} of spec {owner}, whose cases/ and figures/ "
                f"belong to that run: running spec {given.name!r}{where} there would mix its files into "
                f"them, so nothing was written. Give it a folder of its own with --out (its default is "
                f"{default_out(given)}), or add --force to run it there anyway.")
            return
        super().__init__(
            f"run folder {out_dir} holds the results of spec {owner} ({evidence}), not of "
            f"spec {given.name!r}{where} (scene {given.scene!r}); running {given.name!r} "
            f"there would replace them, so nothing was written. Give it a folder of its own "
            f"with --out (its default is {default_out(given)}), or add --force to run it "
            "there anyway (the other spec's summary.nc is then replaced once the sweep "
            "completes; its case files stay and are reused only for identical cases).")


def _nc_attrs(path: Path, names: tuple[str, ...]) -> dict[str, str] | None:
    """Some global attributes of a NetCDF file (None if it cannot be read)."""
    import netCDF4

    try:
        with netCDF4.Dataset(path, "r") as nc:
            have = set(nc.ncattrs())
            return {k: str(nc.getncattr(k)) for k in names if k in have}
    except Exception:  # unreadable: the reuse rules deal with it
        return None


def _owner(folder: Path) -> str | None:
    """The spec whose run ``folder`` is (its summary's title, else its case files' spec
    name), ``"a spec of scene S"`` when they name none, or None if it is no run folder."""
    summary = folder / "summary.nc"
    if summary.is_file():
        got = _nc_attrs(summary, ("title", "scene"))
        if got and "title" in got:
            return f"{got['title']!r}"
    cases = folder / "cases"
    if cases.is_dir():
        for path in sorted(cases.glob("*.nc")):
            got = _nc_attrs(path, (SPEC_ATTR, "mmx_scene"))
            if got and "mmx_scene" in got:
                return f"{got[SPEC_ATTR]!r}" if SPEC_ATTR in got else f"of scene {got['mmx_scene']!r}"
    return None


def _inside_a_run(spec: Spec, out_dir: Path, force: bool) -> list[str]:
    """Refuse a folder inside another run folder (its ``cases/``, ``figures/`` or deeper):
    :class:`FolderInUse` unless ``force``; the note of what ``force`` overrode, else []."""
    for parent in Path(out_dir).resolve().parents:
        owner = _owner(parent)
        if owner is None:
            continue
        shown = next((p for p in Path(out_dir).parents if p.resolve() == parent), parent)
        if not force:
            raise FolderInUse(out_dir, owner, "", spec, inside=shown)
        return [f"--force: running spec {spec.name!r} in {out_dir}, inside the run folder {shown} of spec "
                f"{owner}"]
    return []


def check_out_dir(spec: Spec, out: str | Path, *, force: bool = False) -> list[str]:
    """Refuse to run ``spec`` into a folder that holds another spec's results.

    The folder's owner is the spec named by its ``summary.nc`` (attributes ``title`` and
    ``scene``) or, if there is no readable summary, by its case files (the spec name
    they record, :data:`pipeline.store.SPEC_ATTR`, and their scene; files that record no
    name count by scene only). A case file of one of ``spec``'s own cases (same id: same
    scene and parameters) never counts against it. A folder of the same name and scene
    is ``spec``'s own, however its swept values changed, so resuming works as before.

    Raises :class:`FolderInUse` if the folder belongs to another spec, unless ``force``;
    returns notes on what ``force`` overrode. Writes nothing.
    """
    out_dir = Path(out)
    note = _inside_a_run(spec, out_dir, force)
    if note:
        return note
    summary = out_dir / "summary.nc"
    if summary.is_file():
        got = _nc_attrs(summary, ("title", "scene", "spec_path"))
        if got is not None and "title" in got:
            if (got["title"], got.get("scene", spec.scene)) != (spec.name, spec.scene):
                origin = f", spec file {got['spec_path']}" if got.get("spec_path") else ""
                owner = f"{got['title']!r}"
                evidence = f"its summary.nc: scene {got.get('scene', '?')!r}{origin}"
                if not force:
                    raise FolderInUse(out_dir, owner, evidence, spec)
                return [f"--force: running spec {spec.name!r} in {out_dir}, which held the "
                        f"results of spec {owner} ({evidence}); its summary.nc will be "
                        "replaced"]
            return []
    cases_dir = out_dir / "cases"
    if not cases_dir.is_dir():
        return []
    own = {c.id for c in spec.cases()}
    others: dict[str, int] = {}
    for path in sorted(cases_dir.glob("*.nc")):
        if path.stem in own:
            continue
        got = _nc_attrs(path, (SPEC_ATTR, "mmx_scene"))
        if not got or "mmx_scene" not in got:
            continue
        name = got.get(SPEC_ATTR)
        if name is not None and name != spec.name:
            key = f"{name!r}"
        elif got["mmx_scene"] != spec.scene:
            key = f"{name!r}" if name is not None else f"of scene {got['mmx_scene']!r}"
        else:
            continue
        others[key] = others.get(key, 0) + 1
    if not others:
        return []
    owner = " and ".join(others)
    count = sum(others.values())
    evidence = f"{count} case file{'s' if count != 1 else ''} in {cases_dir}, no summary.nc"
    if not force:
        raise FolderInUse(out_dir, owner, evidence, spec)
    return [f"--force: running spec {spec.name!r} in {out_dir}, which held the results of "
            f"spec {owner} ({evidence})"]
