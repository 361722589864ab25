"""``fes-launch --log-dir DIR``: a directory that holds an earlier run is refused, or emptied
with ``--clean-log-dir``.

An old ``plant_ticks.npz``, exit record or bag in the run directory would be read as this
run's (an old per-tick log used to end a run early, reported as finished).  A latched
emergency stop (``*.estop``, the driver's ``estop_state_file``) is never removed: it stays
latched until an authorised reset (docs/SAFETY.md).
"""
from __future__ import annotations

from fnmatch import fnmatch
from pathlib import Path
import shutil

from fes_graph.params import ConfigError

#: What a run writes into its directory (process logs, run records, per-tick log, bags, key).
RUN_FILES = ("*.log", "*.json", "*.npz", "*.mcap", "auth.key", "ros_logs")
#: Kept across runs, never a reason to refuse: the driver's latched emergency stop.
KEPT = ("*.estop",)


def _matches(path: Path, patterns: tuple[str, ...]) -> bool:
    return any(fnmatch(path.name, p) for p in patterns)


def earlier_run(directory: Path) -> list[Path]:
    """The entries of directory a new run must not find (everything but KEPT), sorted."""
    return sorted(p for p in directory.iterdir() if not _matches(p, KEPT))


def prepare_log_dir(directory: Path, clean: bool) -> None:
    """Create directory, or make sure it holds no earlier run: emptied if clean (only of what a
    run writes), else ConfigError (one line, suggesting --clean-log-dir)."""
    directory.mkdir(parents=True, exist_ok=True)
    old = earlier_run(directory)
    if not old:
        return
    names = ", ".join(p.name for p in old[:3]) + (", ..." if len(old) > 3 else "")
    if not clean:
        raise ConfigError(f"--log-dir {directory}: holds an earlier run ({names}); give --clean-log-dir "
                          f"to empty it, or another directory")
    foreign = [p.name for p in old if not _matches(p, RUN_FILES) and not p.name.startswith(".")]
    if foreign:
        raise ConfigError(f"--log-dir {directory}: not emptied: holds files a run does not write "
                          f"({', '.join(foreign[:3])})")
    for p in old:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
