"""On-disk cache of the solutions on the nodes' start path, like numba's kernel cache.

``scipy.optimize`` (the plant's seated equilibrium, ``plant.seated_equilibrium``) and
``scipy.linalg`` (the inverse model's low-pass, ``expm``) cost more import time than anything
else a node loads, for one small solve each at construction; the arm model needs the seated
pose (the plant's kernels, so numba) and its fuzzy plane (about a second of numpy).  This keeps
each result as the float64 bytes computed, keyed by everything it depends on: the problem's
bytes (the caller's name and input arrays), the source files of the code that computes it
(default: every ``fes_plant_node`` module) and the numpy, scipy and numba versions.  A hit
gives the bit-identical result without importing (or running) what computes it.

Directory: ``$NUMBA_CACHE_DIR/fes_solutions`` when set, else
``fes_plant_node/__pycache__/solutions``; an unwritable directory only means no caching.
"""
from __future__ import annotations

from functools import cache
import hashlib
from importlib.metadata import version
import os
from pathlib import Path
import tempfile
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

_PACKAGE_DIR = Path(__file__).resolve().parent

#: The sources of the code behind a cached result when the caller names none.
PLANT_SOURCES = tuple(sorted(_PACKAGE_DIR.glob("*.py")))


@cache
def _code_digest(sources: tuple[Path, ...]) -> bytes:
    """The digest of the source files and of the numpy, scipy and numba versions."""
    h = hashlib.sha256()
    for path in sources:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    h.update(" ".join(f"{lib} {version(lib)}" for lib in ("numpy", "scipy", "numba")).encode())
    return h.digest()


def cache_dir() -> Path:
    """Where the solutions are kept (module docstring)."""
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    return Path(numba_dir) / "fes_solutions" if numba_dir else _PACKAGE_DIR / "__pycache__" / "solutions"


def problem_key(name: str, *arrays: ArrayLike, sources: tuple[Path, ...] = PLANT_SOURCES) -> str:
    """The cache key of the problem ``name`` with these inputs, computed by the code in sources."""
    h = hashlib.sha256(_code_digest(sources) + name.encode() + b"\0")
    for a in arrays:
        a64 = np.ascontiguousarray(a, dtype=np.float64)
        h.update(repr(a64.shape).encode() + a64.tobytes())
    return h.hexdigest()


def cached(key: str, compute: Callable[[], ArrayLike]) -> np.ndarray:
    """The cached result of key, else compute() (then kept)."""
    result = load_solution(key)
    if result is None:
        result = np.asarray(compute(), dtype=np.float64)
        store_solution(key, result)
    return result


def load_solution(key: str) -> np.ndarray | None:
    """The cached solution of key, None when there is none (or it is unreadable)."""
    try:
        z = np.load(cache_dir() / f"{key}.npy", allow_pickle=False)
    except (OSError, ValueError):
        return None
    return z if z.dtype == np.float64 else None


def store_solution(key: str, z: np.ndarray) -> None:
    """Keep z for key (atomically: parallel nodes may solve the same problem); no error if unwritable."""
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "wb") as fh:
            np.save(fh, np.asarray(z, dtype=np.float64), allow_pickle=False)
        os.replace(tmp, folder / f"{key}.npy")
    except OSError:
        Path(tmp).unlink(missing_ok=True)
