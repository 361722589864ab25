"""Command lines that take both their own options and ROS's: ``PROG [OPTIONS] --ros-args ...``."""
from __future__ import annotations

from typing import Sequence


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the program's own arguments, ``--ros-args`` and everything after it, for rclpy.init)."""
    args = list(argv)
    if "--ros-args" not in args:
        return args, []
    i = args.index("--ros-args")
    return args[:i], args[i:]
