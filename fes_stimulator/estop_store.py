"""The emergency-stop latch and the control operations' replay state, kept on disk so that they
survive a driver restart (no ROS).

The file (JSON, written atomically) holds ``latched`` (with when and why) and
``control_last_seq``: the highest sequence number of an accepted control operation
(``reset_estop`` / ``activate`` / ``deactivate``).  A latched stop writes it; only an
*authorised* reset clears the latch (the file stays, with the replay state).  A driver that
starts and finds the file latched starts latched (output zero) until such a reset, and its
control verifier continues above the stored sequence.  A file that cannot be read or parsed
counts as latched (fails closed).  A file of the earlier format (``latched_at_unix_s`` and
``reason`` only: its existence was the latch) reads as latched.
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
    """The state file at path (its directory is created when needed)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def _state(self) -> dict | None:
        """The file's content; None when there is no file; {"latched": True} when it is unreadable."""
        if not self.path.exists():
            return None
        try:
            state = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {"latched": True, "reason": "state file unreadable"}
        return state if isinstance(state, dict) else {"latched": True, "reason": "state file malformed"}

    def latched(self) -> bool:
        state = self._state()
        return state is not None and state.get("latched", True) is not False

    def control_last_seq(self) -> int | None:
        """The highest accepted control sequence stored (None: none yet)."""
        seq = (self._state() or {}).get("control_last_seq")
        return seq if isinstance(seq, int) and not isinstance(seq, bool) else None

    def _write(self, state: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".estop-", dir=self.path.parent)
        with os.fdopen(fd, "w") as fh:
            json.dump(state, fh)
        os.replace(tmp, self.path)

    def latch(self, reason: str) -> None:
        self._write({**(self._state() or {}), "latched": True, "latched_at_unix_s": time.time(), "reason": reason})

    def clear(self) -> None:
        """The latch cleared; the replay state kept."""
        self._write({"latched": False, "control_last_seq": self.control_last_seq()})

    def store_control_seq(self, seq: int) -> None:
        """An accepted control operation's sequence, kept with the latch."""
        self._write({**(self._state() or {"latched": False}), "control_last_seq": int(seq)})
