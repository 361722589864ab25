"""Checks applied to every value coming in from a message (no ROS imports).

Each check raises :class:`InputError` (a ``ValueError``) naming the field and the offending
value, with a one-word ``reason`` (:data:`REASONS`) that the nodes count; nothing is clamped.
The plausibility ranges below catch unit mistakes (degrees for radians, mm for m) and
corrupt data; they are far outside anything a standing-up movement produces.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

JOINT_ANGLE_MAX_RAD = math.pi          # |phi| of ankle, knee, hip
JOINT_RATE_MAX_RAD_S = 100.0           # |phi_dot|
JOINT_MOMENT_MAX_NM = 2000.0           # |joint moment| when effort is given
SHOULDER_POSITION_MAX_M = 3.0          # |x|, |y| of the shoulder in the ankle frame
SHOULDER_SPEED_MAX_M_S = 20.0          # |x_dot|, |y_dot|
TRUNK_RATE_MAX_RAD_S = 100.0           # |theta3_dot|
FORCE_MAX_N = 10000.0                  # |F| of handle and reaction wrenches
MOMENT_MAX_NM = 2000.0                 # |M| of handle and reaction wrenches
MUSCLE_FORCE_MAX_N = 100000.0          # muscle force [N], >= 0
QUATERNION_TOL = 1e-6                  # planar rotation about z: |qx|, |qy|, |norm - 1|
TIME_SEC_MAX = 2**31 - 1               # builtin_interfaces/Time.sec is int32

#: Why an input was rejected (the nodes count each; ``docs/SAFETY.md``):
#: not_a_number (not convertible to float), nan_or_inf, names (joint/channel names not exactly the
#: expected ones in order), lengths (wrong number of values), range (outside the plausibility range
#: above), orientation (not a planar unit quaternion), stamp (malformed: sec < 0, nanosec >= 1e9),
#: stamp_far (well formed but too far behind the receiving node's clock), stamp_ahead (well formed
#: but ahead of the newest stamp the sender can have sent: ``fes_msgs_py.inputs.StampCheck``),
#: invalid (any other ValueError of a decoder); unauthenticated (signed trust: no valid tag of the run's key, or replayed,
#: stale, future: ``fes_msgs_py.signed``), untrusted_publisher (publishers trust: the topic has a
#: publisher not (yet) identified as expected), implausible (physically impossible:
#: ``fes_msgs_py.plausible``).
REASONS: tuple[str, ...] = ("not_a_number", "nan_or_inf", "names", "lengths", "range", "orientation",
                            "stamp", "stamp_far", "stamp_ahead", "invalid",
                            "unauthenticated", "untrusted_publisher", "implausible")


#: The longest text of a rejection a node keeps (its /diagnostics, its exit record) [characters]:
#: one message of a million names must not become a megabyte in every report.
KEPT_TEXT_MAX_CHARS = 300


def bounded(text: str, max_chars: int = KEPT_TEXT_MAX_CHARS) -> str:
    """text on one line, cut to max_chars with its full length said: what a node keeps of a rejection."""
    if len(text) <= max_chars:
        return " ".join(text.split())
    return f"{' '.join(text[:max_chars].split())}... ({len(text)} characters)"


class InputError(ValueError):
    """A malformed or implausible value from a message; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, message: str, reason: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"InputError reason must be one of {', '.join(REASONS)}, got {reason!r}")
        super().__init__(message)
        self.reason = reason


def as_input_error(exc: ValueError) -> InputError:
    """exc itself if it is an InputError, else an InputError of reason ``invalid`` with its message."""
    return exc if isinstance(exc, InputError) else InputError(str(exc), "invalid")


def finite(field: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{field} must be a number, got {value!r}", "not_a_number") from None
    if not math.isfinite(v):
        raise InputError(f"{field} must be finite, got {v!r}", "nan_or_inf")
    return v


def in_range(field: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    v = finite(field, value)
    if not lo <= v <= hi:
        u = f" {unit}" if unit else ""
        raise InputError(f"{field} must be in [{lo:g}, {hi:g}]{u}, got {v!r}", "range")
    return v


def abs_max(field: str, value: Any, limit: float, unit: str = "") -> float:
    return in_range(field, value, -limit, limit, unit)


def array(field: str, values: Iterable[Any], n: int, names: Sequence[str] | None = None, *,
          lo: float = -math.inf, hi: float = math.inf, unit: str = "") -> tuple[float, ...]:
    """n finite values in [lo, hi]; element names (e.g. joints) label the error."""
    vals = list(values)
    if len(vals) != n:
        raise InputError(f"{field} must have {n} values (one per {'/'.join(names) if names else 'entry'}), "
                         f"got {len(vals)}: {vals!r}", "lengths")
    try:
        out = tuple(map(float, vals))
        if all(math.isfinite(x) and lo <= x <= hi for x in out):
            return out                  # the common case: no label built per element
    except (TypeError, ValueError):
        pass
    for k, v in enumerate(vals):        # a bad element: the first one raises, labelled
        label = f"{field}[{names[k] if names else k}]"
        if math.isfinite(lo) or math.isfinite(hi):
            in_range(label, v, lo, hi, unit)
        else:
            finite(label, v)
    raise AssertionError(f"{field}: a value failed the check but not its labelled repeat")


def names_equal(field: str, got: Iterable[str], expected: Sequence[str]) -> None:
    names = list(got)
    if names != list(expected):
        raise InputError(f"{field} must be {list(expected)} in this order, got {names!r}", "names")


def stamp_ns(field: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{field} must be an int [ns], got {value!r}", "stamp")
    if not 0 <= value <= TIME_SEC_MAX * 10**9 + 999_999_999:
        raise InputError(f"{field} must be in [0, {TIME_SEC_MAX}.999999999 s] as ns, got {value!r}", "stamp")
    return value
