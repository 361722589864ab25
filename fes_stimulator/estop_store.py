"""The emergency-stop latch kept on disk, so that it survives a driver restart (no ROS).

A latched stop writes the file (atomically); only an *authorised* reset removes it.  A driver
that starts and finds the file starts latched (output zero) until such a reset.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import tempfile
import time

STATE_DIR_ENV = "XDG_STATE_HOME"


def default_path(node_name: str, run_dir: str | None) -> Path:
    """<run_dir>/<node>.estop, else $XDG_STATE_HOME (~/.local/state)/fes_standing_up/<node>.estop."""
    if run_dir:
        return Path(run_dir) / f"{node_name}.estop"
    base = os.environ.get(STATE_DIR_ENV) or str(Path.home() / ".local" / "state")
    return Path(base) / "fes_standing_up" / f"{node_name}.estop"


class EstopStore:
    """The latch file at path (its directory is created when needed)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def latched(self) -> bool:
        return self.path.exists()

    def latch(self, reason: str) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".estop-", dir=self.path.parent)
        with os.fdopen(fd, "w") as fh:
            json.dump({"latched_at_unix_s": time.time(), "reason": reason}, fh)
        os.replace(tmp, self.path)

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)
