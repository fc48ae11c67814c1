"""Provenance recorded in every output: package version, git commit, date."""
from __future__ import annotations

import datetime as _dt
from importlib import metadata
from pathlib import Path

__all__ = ["mmx_version", "git_commit", "utc_now"]


def mmx_version() -> str:
    """Installed version of the ``mmx`` distribution (``"unknown"`` if not installed)."""
    try:
        return metadata.version("mmx")
    except metadata.PackageNotFoundError:
        return "unknown"


def _git_dir(start: Path) -> Path | None:
    for d in (start, *start.parents):
        g = d / ".git"
        if g.is_dir():
            return g
        if g.is_file():  # worktree / submodule: "gitdir: <path>"
            text = g.read_text().strip()
            if text.startswith("gitdir:"):
                p = Path(text[len("gitdir:"):].strip())
                return p if p.is_absolute() else (d / p).resolve()
    return None


def git_commit(start: Path | None = None) -> str:
    """Commit hash of the checkout holding this package, read from ``.git`` without running
    git; ``"unknown"`` if there is none or it cannot be read."""
    try:
        g = _git_dir(Path(start or Path(__file__).resolve().parent))
        if g is None:
            return "unknown"
        head = (g / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head or "unknown"
        ref = head[4:].strip()
        common = g
        if (g / "commondir").is_file():
            common = (g / (g / "commondir").read_text().strip()).resolve()
        for base in (g, common):
            f = base / ref
            if f.is_file():
                return f.read_text().strip() or "unknown"
        for base in (g, common):
            packed = base / "packed-refs"
            if packed.is_file():
                for line in packed.read_text().splitlines():
                    parts = line.split()
                    if len(parts) == 2 and parts[1] == ref:
                        return parts[0]
    except OSError:
        pass
    return "unknown"


def utc_now() -> str:
    """Current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
