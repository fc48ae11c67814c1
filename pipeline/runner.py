"""Run a sweep: order the cases, reuse or compute each one, assemble ``summary.nc``.

The unit of work and the rules of reuse are in :mod:`pipeline.cases`; this module runs the
cases of a spec one after the other in this process, or hands them to a Dask cluster
(``client=``, :mod:`pipeline.distributed`), and assembles the summary from the stored case
files either way.

* Serial (default, ``client=None``): every case runs in this process, in
  :func:`order_cases` order, so consecutive cases share the scene's cache. Each case runs
  in a worker thread while this (the main) thread waits in short timed waits, so Ctrl-C
  (KeyboardInterrupt) is seen within a fraction of a second even while a case is inside a
  long native call that releases the GIL (numpy, LAPACK, numba), which would not see the
  interrupt until it returns. The worker thread only computes; this thread writes every
  case file. On an interrupt :func:`run_sweep` raises :class:`SweepInterrupted` (a
  KeyboardInterrupt) saying how many cases are stored; the running case is abandoned (its
  daemon thread is left to the process's exit) and no summary is written.
* Distributed: see :mod:`pipeline.distributed`; a case that fails there is reported and
  the others kept (:class:`SweepFailed`, no summary).

A run folder belongs to one spec (:func:`check_out_dir`): a sweep into a folder whose
``summary.nc`` (or, without one, whose case files) come from a spec of another name or
scene is refused with :class:`FolderInUse` unless ``force=True``.
"""
from __future__ import annotations

import json
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import xarray as xr

from pipeline.cases import CaseFailure, drop_cache, run_case, store_case, stored_case, summary_part
from pipeline.provenance import git_commit, mmx_version, utc_now
from pipeline.scene import Scene
from pipeline.spec import Spec, SweepPoint, drop_unavailable
from pipeline.store import SPEC_ATTR, OutputError, case_path, ensure_writable, remove_stale_tmp, write_atomic

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

__all__ = ["order_cases", "assemble_summary", "run_sweep", "SweepResult", "default_out", "SweepFailed",
           "SweepInterrupted", "SweepEvent", "ProgressFn", "FolderInUse", "check_out_dir"]


def order_cases(spec: Spec, cases: list[SweepPoint]) -> list[SweepPoint]:
    """Stable order in which cases with equal swept ``share_keys`` values are consecutive."""
    keys = [k for k in spec.scene_obj.share_keys if k in spec.sweep]
    pos = {k: spec.dims.index(k) for k in keys}
    return sorted(cases, key=lambda c: tuple(c.index[pos[k]] for k in keys))


def _coord_attrs(scene: Scene, key: str) -> dict[str, str]:
    p = scene.params[key]
    attrs = {"long_name": p.doc or key}
    if p.units:
        attrs["units"] = p.units
    return attrs


def _json_attr(obj: Any) -> str:
    return json.dumps(obj, sort_keys=False)


def assemble_summary(spec: Spec, parts: dict[tuple[int, ...], xr.Dataset]) -> xr.Dataset:
    """Combine per-case summary parts into one Dataset, one dimension per swept key in
    spec order, so ``ds.sel(method="mado", n=80)`` works."""
    scene = spec.scene_obj
    keys = list(spec.dims)
    if not keys:
        ds = parts[()]
    else:
        def nest(prefix: tuple[int, ...]) -> Any:
            depth = len(prefix)
            if depth == len(keys):
                part = parts[prefix]
                return part.expand_dims({k: [spec.sweep[k][i]] for k, i in zip(keys, prefix)})
            return [nest(prefix + (i,)) for i in range(len(spec.sweep[keys[depth]]))]

        ds = xr.combine_nested(nest(()), concat_dim=keys, data_vars="all", coords="different",
                               compat="equals", join="outer", combine_attrs="drop_conflicts")
        ds = ds.transpose(*keys, ...)
        for k in keys:
            ds[k].attrs = _coord_attrs(scene, k)
    ds.attrs = {
        "title": spec.name,
        "description": spec.description,
        "scene": spec.scene,
        "scene_version": str(scene.version),
        "conventions": scene.conventions,
        "spec": spec.text,
        "spec_path": str(Path(spec.path).resolve()) if spec.path else "",
        "spec_sha256": spec.sha256,
        "swept_keys": _json_attr(keys),
        "fixed_params": _json_attr(spec.fixed),
        "n_cases": np.int64(spec.n_cases),
        "mmx_version": mmx_version(),
        "git_commit": git_commit(),
        "date": utc_now(),
    }
    return ds


def default_out(spec: Spec) -> Path:
    """Default run folder ``results/runs/<name>/`` (relative to the working directory)."""
    return Path("results") / "runs" / spec.name


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        summary: the assembled summary (as written to ``summary_path``).
        out_dir, summary_path: where it was written.
        computed, reused: case ids computed in this call / taken from existing files.
        messages: notes such as recomputed corrupted files.
    """

    summary: xr.Dataset
    out_dir: Path
    summary_path: Path
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


class SweepFailed(Exception):
    """Some cases of a distributed sweep failed; the others were stored, no summary written.

    Attributes: ``out_dir``, ``failures`` (:class:`CaseFailure`, in case order),
    ``computed``, ``reused`` (case ids), ``messages`` (as in :class:`SweepResult`).
    """

    def __init__(self, out_dir: Path, failures: list[CaseFailure], computed: list[str],
                 reused: list[str], messages: list[str]):
        self.out_dir = Path(out_dir)
        self.failures = failures
        self.computed = computed
        self.reused = reused
        self.messages = messages
        summary = self.out_dir / "summary.nc"
        total = len(failures) + len(computed) + len(reused)
        old = (f"; the existing {summary} is from an earlier run and was left unchanged"
               if summary.exists() else "")
        head = (f"{len(failures)} of {total} cases failed, so {summary} was not written "
                f"(a summary with missing cases is never written){old}. The "
                f"{len(computed) + len(reused)} good cases ({len(computed)} computed, "
                f"{len(reused)} reused) are stored in {self.out_dir / 'cases'}; running the "
                "sweep again recomputes only the failed cases. Failed cases:")
        super().__init__("\n".join([head, *("  " + f.describe() for f in failures)]))


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by KeyboardInterrupt (Ctrl-C, SIGINT); no summary was written.

    Attributes:
        out_dir: the run folder; its ``cases/`` keeps every case finished before.
        kept: ids of this spec's cases stored there (reused or computed), case order.
        total: number of cases of the spec.
        running: the case that was running (serial path) or None.
        abandoned: the worker thread of ``running`` if it was still busy (a daemon
            thread inside the scene's code; it never writes a file), else None.
        forced: whether ``force=True`` overrode :func:`check_out_dir` (a rerun into
            the same folder then needs it again).
    """

    def __init__(self, out_dir: Path, kept: list[str], total: int,
                 running: SweepPoint | None = None, abandoned: threading.Thread | None = None,
                 forced: bool = False):
        self.out_dir = Path(out_dir)
        self.kept = kept
        self.total = total
        self.running = running
        self.abandoned = abandoned
        self.forced = forced
        super().__init__(f"interrupted: {len(kept)} of {total} cases kept in "
                         f"{self.out_dir / 'cases'}")


@dataclass(frozen=True)
class SweepEvent:
    """One report of :func:`run_sweep` to its ``progress`` callback.

    Attributes:
        kind: what happened:

            * ``"start"``: once, when the run folder is ready, before any case
              (``case`` is None);
            * ``"running"``: the serial path is about to compute ``case``; it is
              reported *before* the scene's ``run`` starts, so a progress display names
              the case being computed;
            * ``"submitted"``: the distributed path sent ``case`` to the cluster (cases
              run there concurrently, in no guaranteed order);
            * ``"reused"``: ``case`` was taken from its stored file, not computed;
            * ``"computed"``: ``case`` was computed and its file written;
            * ``"failed"``: distributed path only, ``case`` produced no result.

            Every case gets exactly one of ``reused``, ``computed`` or ``failed``; a
            ``computed`` or ``failed`` case had a ``running`` or ``submitted`` report
            first.
        done: cases finished (reused, computed or failed), this one included.
        total: number of cases of the sweep.
        case: the case, or None for ``start``.
    """

    kind: str
    done: int
    total: int
    case: SweepPoint | None = None


ProgressFn = Callable[[SweepEvent], None]
"""``progress(event)``, called in the thread that called :func:`run_sweep` (see
:class:`SweepEvent`)."""


# ----------------------------------------------------------------------------- run folder
class FolderInUse(OutputError):
    """The run folder holds the results of another spec (see :func:`check_out_dir`).

    Attributes: ``out_dir``, ``owner`` (the other spec's name, or its scene for case files
    that record no name), ``given`` (the spec that was to run there).
    """

    def __init__(self, out_dir: Path, owner: str, evidence: str, given: Spec):
        self.out_dir = Path(out_dir)
        self.owner = owner
        self.given = given
        where = f" ({given.path})" if given.path else ""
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


# ----------------------------------------------------------------------------- sweeps
_POLL = 0.1
"""Seconds between checks for KeyboardInterrupt while a case runs in its thread."""


def _run_case_in_thread(scene_name: str, case: SweepPoint) -> xr.Dataset:
    """``run_case(scene_name, case.params)`` in a daemon thread; this thread waits in
    short timed waits so that KeyboardInterrupt reaches it at once. On an interrupt the
    worker is abandoned (see :class:`SweepInterrupted`): it keeps running to the end of
    its native call but never writes anything, and the scene's cache is dropped so a
    later sweep in this process does not share it with the abandoned thread."""
    box: dict[str, Any] = {}
    finished = threading.Event()

    def work() -> None:
        try:
            box["result"] = run_case(scene_name, case.params)
        except BaseException as e:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = e
        finally:
            finished.set()

    worker = threading.Thread(target=work, name=f"mmx-case-{case.id}", daemon=True)
    worker.start()
    try:
        while not finished.wait(_POLL):
            pass
    except KeyboardInterrupt:
        if worker.is_alive():
            drop_cache(scene_name)
            raise _Abandoned(worker) from None
        raise
    if "error" in box:
        raise box["error"]
    return box["result"]


def _inode(path: Path) -> int | None:
    try:
        return path.stat().st_ino
    except OSError:
        return None


class _Abandoned(KeyboardInterrupt):
    def __init__(self, thread: threading.Thread):
        super().__init__()
        self.thread = thread


def run_sweep(spec: Spec, out: str | Path | None = None, *,
              progress: ProgressFn | None = None,
              log: Callable[[str], None] | None = None,
              client: "Client | None" = None,
              retries: int = 0, force: bool = False) -> SweepResult:
    """Run every case of ``spec`` not already stored under ``out`` and write the summary.

    Each finished case is written atomically to ``out/cases/<case_id>.nc`` so an
    interrupted sweep resumes where it stopped; stored cases are reused only if their
    recorded parameters and scene version match (else, or if unreadable, recomputed with
    a message). The summary is always assembled from the stored case files, so a resumed
    sweep gives the same summary as an uninterrupted one.

    ``out`` must not hold another spec's results (:func:`check_out_dir`): that raises
    :class:`FolderInUse` before anything is written, unless ``force``.

    ``progress`` gets a :class:`SweepEvent` per step: ``start``, then per case
    ``running`` (before it is computed) and ``computed``, or ``reused``.

    With ``client`` (a :class:`distributed.Client`, e.g. from :func:`pipeline.distributed.dask_client`) the
    cases to compute are submitted as Dask tasks (``retries`` is passed to
    ``Client.submit``: re-runs after an exception; a worker dying is handled by the
    scheduler's ``allowed-failures`` regardless) and stored by this process as they
    complete. If any case fails, the others are still completed and stored, and
    :class:`SweepFailed` is raised instead of writing a summary. Without ``client`` every
    case runs in this process (in a worker thread, one at a time) and the first exception
    propagates.

    KeyboardInterrupt (Ctrl-C) becomes :class:`SweepInterrupted`, raised within about
    0.1 s also while a case is in native code; the cases stored so far are kept, no
    summary is written.

    Raises :class:`pipeline.store.OutputError` if ``out`` cannot be written.
    """
    spec, skipped = drop_unavailable(spec)  # before anything is written
    scene = spec.scene_obj
    out_dir = Path(out) if out is not None else default_out(spec)
    overridden = check_out_dir(spec, out_dir, force=force)
    ensure_writable(out_dir)
    cases_dir = ensure_writable(out_dir / "cases")
    messages: list[str] = []

    def note(msg: str) -> None:
        messages.append(msg)
        if log:
            log(msg)

    for msg in overridden:
        note(msg)
    for p in remove_stale_tmp(cases_dir):
        note(f"removed unfinished temporary file {p}")
    for msg in skipped:
        note(msg)

    cases = order_cases(spec, spec.cases())
    total = len(cases)

    def report(kind: str, done: int, case: SweepPoint | None = None) -> None:
        if progress:
            progress(SweepEvent(kind, done, total, case))

    parts: dict[tuple[int, ...], xr.Dataset] = {}
    computed: list[str] = []
    reused: list[str] = []
    running: SweepPoint | None = None
    storing: dict[str, tuple[Path, int | None]] = {}  # case id -> (file, inode before)

    def store(ds: xr.Dataset, case: SweepPoint) -> xr.Dataset:
        """Write a computed case; ``computed`` lists it once its file is in place."""
        path = case_path(out_dir, case)
        storing[case.id] = (path, _inode(path))
        stored = store_case(ds, path, case, scene, spec.name)
        computed.append(case.id)
        del storing[case.id]
        return stored

    def interrupted(abandoned: threading.Thread | None = None) -> SweepInterrupted:
        done = set(computed) | set(reused)
        # a case interrupted while being stored is kept if its new file is in place
        # (write_atomic renames a complete file onto the path: a new inode)
        done |= {cid for cid, (path, before) in storing.items()
                 if _inode(path) not in (None, before)}
        return SweepInterrupted(out_dir, [c.id for c in cases if c.id in done], total,
                                running, abandoned, forced=bool(overridden))

    try:
        report("start", 0)
        if client is None:
            for i, case in enumerate(cases):
                stored = stored_case(out_dir, case, scene, note)
                if stored is None:
                    running = case
                    report("running", i, case)
                    ds = _run_case_in_thread(spec.scene, case)
                    running = None
                    stored = store(ds, case)
                    kind = "computed"
                else:
                    reused.append(case.id)
                    kind = "reused"
                parts[case.index] = summary_part(stored, scene)
                report(kind, i + 1, case)
        else:
            from pipeline.distributed import sweep_on_client

            failures = sweep_on_client(client, spec, cases, out_dir, parts, computed, reused,
                                        report, note, retries, store)
            if failures:
                raise SweepFailed(out_dir, failures, computed, reused, messages)

        summary = assemble_summary(spec, parts)
        summary_path = write_atomic(summary, out_dir / "summary.nc")
    except _Abandoned as e:
        raise interrupted(e.thread) from None
    except SweepInterrupted:
        raise
    except KeyboardInterrupt:
        raise interrupted() from None
    return SweepResult(summary, out_dir, summary_path, computed, reused, messages)
