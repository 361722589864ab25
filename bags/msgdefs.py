"""Message definitions as rosbag2 stores them in an MCAP schema (encoding ``ros2msg``).

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource::get_full_text``, used by the MCAP storage
plugin) writes, for a root type:

* the root type's ``.msg`` file text, verbatim (comments included);
* then, depth first, for every dependency not yet written (each type once, the set of seen
  types shared across the whole walk, the dependencies of one file in sorted order):
  ``"\\n"`` + a line of 80 ``=`` + ``"\\n"`` + ``"MSG: <dep>\\n"`` + that file's text (and its own
  dependencies after it).

Dependencies are found with rosbag2's regex over the file text: a line starting with a type
token (optionally followed by ``[...]``) and whitespace; primitive types are skipped; a type
without a package (``Header`` inside std_msgs) gets the package of the file it appears in.
The name after ``MSG:`` is the type as written in the field (``std_msgs/Header``, no ``/msg/``),
which is exactly what rosbag2 writes.

``.msg`` files are found through ``ament_index_python`` (``share/<pkg>/msg/<Type>.msg``); with
the pip wheels that needs ``AMENT_PREFIX_PATH`` to include the venv prefix. As a fallback, when
the package is not in the ament index, ``sys.prefix/share`` is tried (the venv prefix).

Also here (ROS-free): the type hash (``RIHS01_...``) from the generated ``share/<pkg>/msg/<Type>.json``
and :func:`stamp_field`, which tells whether the CDR of a type starts with a time stamp
(``std_msgs/Header`` or ``builtin_interfaces/Time`` as first field).
"""
from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

SEPARATOR = "=" * 80

# rosbag2: MSG_FIELD_TYPE_REGEX{R"((?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+)"}
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


class DefinitionNotFoundError(LookupError):
    """No ``.msg`` file for a type (package not installed or AMENT_PREFIX_PATH not set)."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'msg', 'Type')``; ValueError otherwise."""
    m = _TYPE_RE.match(type_name)
    if not m:
        raise ValueError(f"type_name must be 'pkg/msg/Type' or 'pkg/Type', got {type_name!r}")
    pkg, ns, name = m.groups()
    return pkg, ns or "msg", name


def normalize_type(type_name: str) -> str:
    """``'pkg/Type'`` -> ``'pkg/msg/Type'`` (``'pkg/msg/Type'`` unchanged)."""
    pkg, ns, name = split_type(type_name)
    return f"{pkg}/{ns}/{name}"


@functools.lru_cache(maxsize=None)
def _share_dir(pkg: str) -> Path:
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
        try:
            return Path(get_package_share_directory(pkg))
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover - ament_index_python ships with rclpy
        pass
    for prefix in (os.environ.get("VIRTUAL_ENV"), sys.prefix):
        if prefix and (Path(prefix) / "share" / pkg).is_dir():
            return Path(prefix) / "share" / pkg
    raise DefinitionNotFoundError(
        f"package {pkg!r} not found in the ament index (is AMENT_PREFIX_PATH set to the venv "
        f"prefix, e.g. export AMENT_PREFIX_PATH={sys.prefix}?)")


def definition_path(type_name: str, ext: str = ".msg") -> Path:
    """Path of the ``.msg`` (or ``.json``/``.idl``) file of a type."""
    pkg, ns, name = split_type(type_name)
    path = _share_dir(pkg) / ns / f"{name}{ext}"
    if not path.is_file():
        raise DefinitionNotFoundError(f"no {ext} definition for {type_name!r} (looked at {path})")
    return path


@functools.lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """The verbatim text of a type's ``.msg`` file."""
    return definition_path(type_name).read_text(encoding="utf-8")


def dependencies(text: str, package_context: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, as rosbag2 finds them (sorted, unique)."""
    deps = set()
    for m in _FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if "/" in t else f"{package_context}/{t}")
    return sorted(deps)  # std::set<std::string> order


@functools.lru_cache(maxsize=None)
def full_text(type_name: str, max_depth: int = 50) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 writes it in MCAP."""
    seen: set[str] = set()

    def walk(t: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"max recursion depth resolving definition of {type_name!r}")
        text = msg_text(t)
        out = text
        for dep in dependencies(text, split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + SEPARATOR + "\n" + f"MSG: {dep}\n" + walk(dep, depth - 1)
        return out

    return walk(type_name, max_depth)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """``RIHS01_...`` hash of a type from its generated ``.json`` description; '' if unknown."""
    full = normalize_type(type_name)
    try:
        data = json.loads(definition_path(full, ".json").read_text(encoding="utf-8"))
    except (DefinitionNotFoundError, ValueError, OSError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


def first_field_type(type_name: str) -> str | None:
    """Type of the first (non-constant) field of a message, package-qualified; None if empty."""
    pkg = split_type(type_name)[0]
    for line in msg_text(type_name).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split(None, 1)
        if len(parts) < 2 or "=" in parts[1]:
            continue  # constant definition such as 'uint8 FOO=1'
        t = re.sub(r"\[.*\]$", "", parts[0])
        if t in PRIMITIVE_TYPES or "<=" in t:
            return t
        return normalize_type(t if "/" in t else f"{pkg}/{t}")
    return None


_STAMP_TYPES = {"std_msgs/msg/Header", "builtin_interfaces/msg/Time"}


@functools.lru_cache(maxsize=None)
def stamp_field(type_name: str) -> bool:
    """True when the CDR body of ``type_name`` starts with ``int32 sec, uint32 nanosec``.

    That is the case when the first field is a ``std_msgs/Header`` (whose first field is
    ``builtin_interfaces/Time stamp``) or a ``builtin_interfaces/Time`` (rosgraph_msgs/Clock).
    """
    try:
        return first_field_type(type_name) in _STAMP_TYPES
    except (DefinitionNotFoundError, ValueError):
        return False
