"""NetCDF storage: atomic writes, case files with their parameters, summary files.

Layout of a run folder ``DIR`` (default ``results/runs/<name>/``)::

    DIR/summary.nc            the sweep, one dimension per swept key
    DIR/cases/<case_id>.nc    one file per case, written atomically when it finishes

A case file's global attributes record what it was computed for (``mmx_case_params``:
canonical JSON of the resolved parameters, ``mmx_case_hash``: its sha256, the scene name
and version); :func:`read_case` reuses a file only if they match, so a changed spec or
scene version is recomputed, and an unreadable (e.g. truncated) file is reported.
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import xarray as xr

from pipeline.accessor import MmxAccessor  # noqa: F401  (registers ds.mmx; re-exported)
from pipeline.points import SweepPoint, canonical_json, case_hash, case_id

__all__ = ["OutputError", "StoreError", "ensure_writable", "write_atomic", "case_path",
           "read_case", "CaseRead", "case_attrs", "remove_stale_tmp", "open_summary", "find_summary", "CASE_ATTRS", "SPEC_ATTR", "SPEC_PATH_ATTR",
           "TMP_SUFFIX"]

TMP_SUFFIX = ".nc.tmp"
CASE_ATTRS = ("mmx_case_id", "mmx_case_hash", "mmx_case_params", "mmx_scene",
              "mmx_scene_version")
SPEC_ATTR = "mmx_spec"
"""Global attribute of a case file: the name of the spec whose sweep wrote it (used to
tell whose results a run folder holds; not part of the reuse check, and older files lack
it)."""
SPEC_PATH_ATTR = "mmx_spec_path"
"""Global attribute of a case file: the absolute path of that spec's file, when it had one
(says how to finish an interrupted sweep; not part of the reuse check)."""


class OutputError(Exception):
    """An output location cannot be created or written."""


class StoreError(Exception):
    """A stored file cannot be found or read."""


def ensure_writable(folder: Path) -> Path:
    """Create ``folder`` (with parents) and prove it is writable, or raise :class:`OutputError`."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".mmx-probe-", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        reason = e.strerror or str(e)
        raise OutputError(
            f"cannot write to output folder {folder}: {reason}"
            f"{' (' + str(e.filename) + ')' if e.filename and str(e.filename) != str(folder) else ''}. "
            "Choose another folder with --out or fix its permissions.") from None
    return folder


def _umask() -> int:
    """This process's umask (read without changing it where Linux tells it)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(ds: xr.Dataset, path: Path) -> Path:
    """Write ``ds`` to a temporary file in the same folder, then ``os.replace`` it onto ``path``.

    A reader therefore sees either the old file or the complete new one, never a partial file.
    The file gets the mode any new file of the user gets (``0666`` less the umask), not the
    temporary file's ``0600``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.stem + "-", suffix=TMP_SUFFIX)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="netcdf4")
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def remove_stale_tmp(folder: Path) -> list[Path]:
    """Delete temporary files left by an interrupted write in ``folder``; return them."""
    removed = []
    for p in Path(folder).glob("." + "*" + TMP_SUFFIX):
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


def case_path(folder: Path, case: SweepPoint) -> Path:
    return Path(folder) / "cases" / f"{case.id}.nc"


@dataclass
class CaseRead:
    """Result of trying to reuse a case file.

    Attributes:
        dataset: the loaded case, or None if it must be (re)computed.
        reason: why it cannot be reused ("" if missing or reused).
    """

    dataset: xr.Dataset | None
    reason: str = ""


def case_attrs(scene: str, params: dict[str, Any], scene_version: str) -> dict[str, Any]:
    """The global attributes identifying a case file."""
    return {
        "mmx_case_id": case_id(scene, params),
        "mmx_case_hash": case_hash(scene, params),
        "mmx_case_params": canonical_json(params),
        "mmx_scene": scene,
        "mmx_scene_version": str(scene_version),
    }


def read_case(path: Path, case: SweepPoint, scene_version: str) -> CaseRead:
    """Load a stored case if it exists, is readable and was computed for exactly this case."""
    path = Path(path)
    if not path.exists():
        return CaseRead(None)
    try:
        ds = xr.load_dataset(path, engine="netcdf4")
    except Exception as e:  # any failure to read means: recompute
        return CaseRead(None, f"case file {path} is corrupted or unreadable "
                              f"({type(e).__name__}: {str(e)[:200]}); recomputing it")
    want = case_attrs(case.scene, case.params, scene_version)
    missing = [k for k in CASE_ATTRS if k not in ds.attrs]
    if missing:
        return CaseRead(None, f"case file {path} lacks its case attributes "
                              f"({', '.join(missing)}); recomputing it")
    if ds.attrs["mmx_scene_version"] != want["mmx_scene_version"]:
        return CaseRead(None, f"case file {path} was computed by scene version "
                              f"{ds.attrs['mmx_scene_version']!r}, now "
                              f"{want['mmx_scene_version']!r}; recomputing it")
    stored = ds.attrs["mmx_case_params"]
    try:
        same = json.loads(stored) == case.params and ds.attrs["mmx_case_hash"] == want["mmx_case_hash"]
    except (TypeError, ValueError):
        same = False
    if not same or ds.attrs["mmx_scene"] != case.scene:
        return CaseRead(None, f"case file {path} was computed for other parameters "
                              f"({str(stored)[:200]}); recomputing it")
    return CaseRead(ds)


def find_summary(dir_or_file: str | Path) -> Path:
    """``summary.nc`` in a run folder, or the given NetCDF file itself."""
    p = Path(dir_or_file)
    if p.is_dir():
        p = p / "summary.nc"
    if not p.is_file():
        unfinished = _unfinished(p.parent) if p.name == "summary.nc" else ""
        raise StoreError(f"no summary file at {p}" + (unfinished or " (give a run folder containing "
                                                      "summary.nc, or a .nc file)"))
    return p


def _unfinished(folder: Path) -> str:
    """What to say of a run folder with case files and no summary: whose sweep it was, how
    many cases it kept, and the command that finishes it ("" if it holds no case file)."""
    import netCDF4

    files = sorted((folder / "cases").glob("*.nc")) if (folder / "cases").is_dir() else []
    name = spec_path = None
    for f in files:
        try:
            with netCDF4.Dataset(f, "r") as nc:
                attrs = set(nc.ncattrs())
                name = nc.getncattr(SPEC_ATTR) if SPEC_ATTR in attrs else name
                spec_path = nc.getncattr(SPEC_PATH_ATTR) if SPEC_PATH_ATTR in attrs else spec_path
        except Exception:  # noqa: BLE001 - an unreadable case file is recomputed by the sweep
            continue
        if name is not None:
            break
    if not files:
        return ""
    whose = f" of spec {name!r}" if name else ""
    spec = spec_path or "SPEC"
    return (f": the sweep{whose} into {folder} did not finish ({len(files)} of its cases are stored in "
            f"{folder / 'cases'}; it was interrupted, or some of its cases failed). mmx sweep {spec} --out "
            f"{folder} finishes it, reusing the stored cases, and writes the summary")


def open_summary(dir_or_file: str | Path) -> xr.Dataset:
    """Load a summary (fully into memory; the file is closed afterwards)."""
    p = find_summary(dir_or_file)
    try:
        ds = xr.load_dataset(p, engine="netcdf4")
    except Exception as e:
        raise StoreError(f"cannot read {p}: {type(e).__name__}: {e}") from None
    for k in ("scene", "spec"):
        if k not in ds.attrs:
            raise StoreError(f"{p} is not an mmx summary (no {k!r} attribute)")
    return ds
