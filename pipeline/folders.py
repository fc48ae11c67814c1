"""Run folders: the rules of what a run folder holds, in one object (:class:`RunFolder`).

A run folder belongs to one spec (:func:`check_out_dir`): a sweep into a folder whose
``summary.nc`` (or, without one, whose case files) come from a spec of another name or
scene, or into a folder inside another run folder, is refused with :class:`FolderInUse`
unless ``force=True``. Its ``cases/`` holds one file per case, written atomically and read
back (:meth:`RunFolder.store`) and reused only if its recorded parameters and scene
version match (:meth:`RunFolder.stored`); its ``summary.nc`` is written last, from the case
files.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from pipeline.spec import Spec
from pipeline.store import (SPEC_ATTR, SPEC_PATH_ATTR, OutputError, StoreError, case_path, ensure_writable, read_case,
                            remove_stale_tmp, write_atomic)

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

    from pipeline.points import SweepPoint
    from pipeline.scene import Scene

__all__ = ["default_out", "FolderInUse", "check_out_dir", "RunFolder"]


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


@dataclass(frozen=True)
class RunFolder:
    """A sweep's run folder and its rules (see the module docstring).

    Attributes:
        path: the folder.
        force: run there even if it holds another spec's results (:func:`check_out_dir`).
    """

    path: Path
    force: bool = False

    def __post_init__(self):
        object.__setattr__(self, "path", Path(self.path))

    @classmethod
    def of(cls, spec: Spec, out: str | Path | None = None, force: bool = False) -> "RunFolder":
        """The folder ``out``, or the spec's default ``results/runs/<name>/``."""
        return cls(Path(out) if out is not None else default_out(spec), force)

    @property
    def cases(self) -> Path:
        return self.path / "cases"

    @property
    def summary(self) -> Path:
        return self.path / "summary.nc"

    def check(self, spec: Spec) -> list[str]:
        """Whether ``spec`` may run here (:func:`check_out_dir`: :class:`FolderInUse` if not);
        the notes of what ``force`` overrode. Writes nothing."""
        return check_out_dir(spec, self.path, force=self.force)

    def prepare(self) -> list[str]:
        """Create the folder and its ``cases/`` (:class:`~pipeline.store.OutputError` if they
        cannot be written) and remove unfinished temporary files; the notes of what was
        removed."""
        ensure_writable(self.path)
        ensure_writable(self.cases)
        return [f"removed unfinished temporary file {p}" for p in remove_stale_tmp(self.cases)]

    def case_path(self, case: "SweepPoint") -> Path:
        return case_path(self.path, case)

    def stored(self, case: "SweepPoint", scene: "Scene",
               note: Callable[[str], None] | None = None) -> "xr.Dataset | None":
        """The stored result of ``case`` if it can be reused, else None (the reason a file
        was not reused, if there is one, goes to ``note``)."""
        got = read_case(self.case_path(case), case, scene.version)
        if got.dataset is None and got.reason and note:
            note(got.reason)
        return got.dataset

    def store(self, ds: "xr.Dataset", case: "SweepPoint", scene: "Scene", spec: Spec) -> "xr.Dataset":
        """Write a computed case atomically and read it back (the summary is built from files).

        The file also records the spec's name (:data:`pipeline.store.SPEC_ATTR`), which
        :func:`check_out_dir` reads, and its file (``SPEC_PATH_ATTR``), which tells how to
        finish an interrupted sweep; they do not take part in reuse."""
        path = self.case_path(case)
        ds = ds.copy()
        ds.attrs[SPEC_ATTR] = spec.name
        if spec.path:
            ds.attrs[SPEC_PATH_ATTR] = str(Path(spec.path).resolve())
        write_atomic(ds, path)
        got = read_case(path, case, scene.version)
        if got.dataset is None:  # pragma: no cover - the file was just written
            raise StoreError(f"cannot read back {path}: {got.reason}")
        return got.dataset

    def write_summary(self, summary: "xr.Dataset") -> Path:
        return write_atomic(summary, self.summary)
