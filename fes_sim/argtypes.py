"""argparse `type=` converters shared by the command-line tools: a bad value is an
argparse error (one line, exit 2), never clamped."""
from __future__ import annotations

import argparse
import math


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    value = nonnegative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


#: The largest ROS_DOMAIN_ID (ROS 2's documented range on Linux is 0..232; Fast DDS's port
#: formula overflows above it).
DOMAIN_ID_MAX = 232


def domain_id(text: str) -> int:
    """A ROS_DOMAIN_ID: 0..232."""
    value = nonnegative_int(text)
    if value > DOMAIN_ID_MAX:
        raise argparse.ArgumentTypeError(f"must be a ROS_DOMAIN_ID 0..{DOMAIN_ID_MAX}, got {text!r}")
    return value


#: The Foxglove app's default WebSocket port (fes-foxglove, fes-launch / fes-replay --foxglove).
FOXGLOVE_PORT = 8765
#: Where the live view listens by default (loopback: other machines only when asked, --host).
FOXGLOVE_HOST = "127.0.0.1"


def port_number(text: str) -> int:
    """A TCP port: 0 (any free one) .. 65535."""
    value = nonnegative_int(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"must be a port number 0..65535, got {text!r}")
    return value


def port_free(host: str, port: int) -> str | None:
    """None when a server can listen on host:port now, else why not (the OS's reason).

    Checked before a run starts, so a taken port fails the run at once, not after the graph is
    up; the port is released again at once (a server started later can still lose a race)."""
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            return exc.strerror or str(exc)
    return None

