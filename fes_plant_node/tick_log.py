"""The plant node's per-tick log (NPZ): its columns, its streaming writer and its reader.

Written by ``PlantLoop.write_log`` through :class:`TickLog`; read here without loading the
plant (so ``fes-launch``'s summary does not import numba or the kernels).

**Memory stays flat at any duration**: :class:`TickLog` holds one preallocated chunk of
``chunk_rows`` rows per column (default :data:`CHUNK_ROWS`, about 1.2 MB for all columns);
a full chunk is appended to that column's spool file (raw bytes, in a private directory
beside the log, removed when the log is written or the process exits) and the buffer reused
as the next row comes.
The NPZ is built at exit by streaming each column's spool file and its last, partial chunk
into the zip (stored, zip64, one ``.npy`` member per column: what ``np.savez`` writes), so
writing it needs no more memory either.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile

import numpy as np

from fes_msgs_py.channels import N_CHANNELS

#: Per-tick log columns written by PlantLoop.write_log (arrays over ticks k = 0..n-1): dtype and
#: the shape of one row.
LOG_LAYOUT: dict[str, tuple[type, tuple[int, ...]]] = {
    "t_ns": (np.int64, ()), "joint_angle_rad": (np.float64, (3,)), "joint_rate_rad_s": (np.float64, (3,)),
    "theta_rad": (np.float64, (3,)), "hip_xy_m": (np.float64, (2,)), "shoulder_xy_m": (np.float64, (2,)),
    "seat_force_n": (np.float64, (2,)), "ground_force_n": (np.float64, (2,)), "cop_m": (np.float64, ()),
    "cop_ok": (np.bool_, ()), "load": (np.float64, (3,)), "applied_pw_us": (np.float64, (N_CHANNELS,)),
    "applied_f_hz": (np.float64, (N_CHANNELS,)), "missed_load": (np.bool_, ()),
    "missed_applied": (np.bool_, ()), "latency_ns": (np.int64, ()), "input_stamp_ns": (np.int64, ())}
LOG_COLUMNS = tuple(LOG_LAYOUT)

#: Rows held in memory per column before they are spooled to disk.
CHUNK_ROWS = 4096

_COPY_BYTES = 1 << 20          # streaming block [bytes]


class TickLog:
    """Rows appended in ``LOG_COLUMNS`` order; a value of a row still in memory may be set
    later (:meth:`set`: a latency that arrives after its tick was logged).

    spool_dir: where the spool directory is made (the log's own directory; None: the system's
    temporary directory)."""

    def __init__(self, spool_dir: str | None = None, chunk_rows: int = CHUNK_ROWS) -> None:
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows!r}")
        self.chunk_rows = chunk_rows
        try:
            self._dir = tempfile.TemporaryDirectory(prefix=".plant-log-spool-", dir=spool_dir)
        except OSError as exc:
            raise ValueError(f"per-tick log spool in {spool_dir}: {exc.strerror}") from None
        self._buf = {k: np.empty((chunk_rows, *shape), dtype) for k, (dtype, shape) in LOG_LAYOUT.items()}
        self._spool = {k: open(os.path.join(self._dir.name, f"{k}.bin"), "w+b") for k in LOG_COLUMNS}
        self.rows = 0                  # rows appended
        self.flushed_rows = 0          # rows on disk (rows < flushed_rows can no longer be set)

    def append(self, row: tuple) -> None:
        """Append one row; a full chunk is spooled first (so the newest row can always be set)."""
        if self.rows - self.flushed_rows == self.chunk_rows:
            self._flush()
        i = self.rows - self.flushed_rows
        for buf, value in zip(self._buf.values(), row, strict=True):
            buf[i] = value
        self.rows += 1

    def set(self, name: str, row: int, value) -> bool:
        """Set column `name` of a row still in memory; False (nothing set) once it was spooled."""
        if not self.flushed_rows <= row < self.rows:
            return False
        self._buf[name][row - self.flushed_rows] = value
        return True

    def _flush(self) -> None:
        n = self.rows - self.flushed_rows
        for k, f in self._spool.items():
            f.write(self._buf[k][:n].tobytes())
        self.flushed_rows = self.rows

    def column(self, name: str) -> np.ndarray:
        """One column read back whole (for tests and short runs: this one is in memory)."""
        dtype, shape = LOG_LAYOUT[name]
        f = self._spool[name]
        f.flush()
        on_disk = np.fromfile(f.name, dtype=dtype).reshape(-1, *shape)
        return np.concatenate([on_disk, self._buf[name][:self.rows - self.flushed_rows]])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: self.column(k) for k in LOG_COLUMNS}

    def write_npz(self, path: str, stats: dict) -> None:
        """The columns + stats (JSON string, key ``stats_json``) as NPZ at `path`, streamed
        column by column; written atomically (tmp file beside it + rename)."""
        directory = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(prefix=".plant-log-", suffix=".npz", dir=directory)
        os.close(fd)
        try:
            with zipfile.ZipFile(tmp, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                for k, (dtype, shape) in LOG_LAYOUT.items():
                    with zf.open(f"{k}.npy", "w", force_zip64=True) as out:
                        np.lib.format.write_array_header_1_0(out, {
                            "descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False,
                            "shape": (self.rows, *shape)})
                        spool = self._spool[k]
                        spool.flush()
                        spool.seek(0)
                        shutil.copyfileobj(spool, out, _COPY_BYTES)
                        spool.seek(0, os.SEEK_END)
                        out.write(self._buf[k][:self.rows - self.flushed_rows].tobytes())
                with zf.open("stats_json.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array(out, np.array(json.dumps(stats)), allow_pickle=False)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def close(self) -> None:
        """Remove the spool files (the log can no longer be written)."""
        for f in self._spool.values():
            f.close()
        self._dir.cleanup()


def read_plant_log(path: str) -> tuple[dict[str, np.ndarray], dict]:
    """(columns, stats) of a log written by PlantLoop.write_log."""
    with np.load(path) as z:
        cols = {k: z[k] for k in z.files if k != "stats_json"}
        stats = json.loads(str(z["stats_json"]))
    return cols, stats
