"""Reference trajectory the patient tries to follow: desired shoulder pose and rates (Sec. II-B).

The paper's measured reference (from [10]) is not available; MODEL.md [assumed] defines a
synthetic one of minimum-jerk segments (MinJerkReference), and a measured one can be loaded
from CSV (load_reference_csv -> TabulatedReference).

Quantities: shoulder position x_m, y_m [m] in the ankle frame (x anterior, y up), trunk
inclination trunk_rad = theta3 [rad] from vertical (+ leaning forward), and their rates
[m/s], [rad/s] (fes_msgs_py.joints sign conventions).

Run ``python -m arm_model_node.reference`` to rewrite the sample CSV in arm_model_node/data/.
"""
from __future__ import annotations

from bisect import bisect_right
import csv
from dataclasses import dataclass, fields, replace
import math
from pathlib import Path
from typing import NamedTuple, Protocol, Sequence

import numpy as np

#: CSV columns, in order of writing (header required when reading; extra columns are ignored).
CSV_COLUMNS: tuple[str, ...] = ("t_s", "shoulder_x_m", "shoulder_y_m", "trunk_inclination_rad")
#: The sample CSV written by write_default_sample().
DEFAULT_SAMPLE_CSV = Path(__file__).parent / "data" / "reference_min_jerk_default.csv"
#: Shapes of the lean segment of the shoulder: "arc" (default: the rigid HAT turns about the
#: seated hip, which stays on the seat) or "line" (a straight min-jerk segment, the literal
#: reading of MODEL.md's "minimum-jerk segments").
LEAN_PATHS: tuple[str, ...] = ("arc", "line")


class DesiredShoulder(NamedTuple):
    """Desired shoulder position [m], trunk inclination theta3 [rad] and their rates."""

    x_m: float
    y_m: float
    trunk_rad: float
    x_dot_m_s: float
    y_dot_m_s: float
    trunk_dot_rad_s: float


class Reference(Protocol):
    """Anything that gives the desired shoulder state at time t_s [s]."""

    def desired(self, t_s: float) -> DesiredShoulder:
        """Desired shoulder pose and rates at t_s [s]."""
        ...


def min_jerk(t_s: float, start_s: float, end_s: float) -> tuple[float, float]:
    """Minimum-jerk progress s [-] from 0 to 1 over [start_s, end_s] and ds/dt [1/s].

    s = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = (t - start) / (end - start); held at 0 before and
    1 after the segment, so s, ds/dt and d2s/dt2 are continuous and ds/dt = 0 at both ends.
    """
    if t_s <= start_s:
        return 0.0, 0.0
    if t_s >= end_s:
        return 1.0, 0.0
    duration = end_s - start_s
    tau = (t_s - start_s) / duration
    tau2 = tau * tau
    return tau2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau)), \
        30.0 * tau2 * (1.0 - tau) * (1.0 - tau) / duration


@dataclass(frozen=True)
class ReferenceParams:
    """Timing and geometry of the synthetic minimum-jerk reference (MODEL.md [assumed]).

    Positions in the ankle frame [m]; defaults: shank 0.45 m inclined 15 deg forward (feet
    placed back, SeatParams.seated_shank_deg), thigh 0.50 m horizontal (Table IV), l_sh 0.50 m
    (MODEL.md [assumed]), so the seated hip is at (-0.384, 0.435) m and the standing shoulder at
    (0, 1.45) m.  The runner replaces the seated pose by the plant's own (`from_initial_pose`).
    Ranges (MODEL.md, revised): lean 30-40 deg with hip flexion <= 125 deg; the timing was
    chosen by the sweep of `fes-study pose` (docs/POSE.md).
    """

    #: Lean phase start [s]: shoulder and trunk leave the seated pose (MODEL.md [assumed]).
    lean_start_s: float = 0.3
    #: Lean phase end [s]: trunk at lean_angle_rad, thigh still horizontal (MODEL.md [assumed]).
    lean_end_s: float = 1.2
    #: Rise phase start [s]: shoulder leaves the lean pose (MODEL.md [assumed]).
    rise_start_s: float = 1.2
    #: Rise phase end [s]: shoulder at the standing position (MODEL.md [assumed]; a 1.7 s rise,
    #: chosen by `fes-study pose`, docs/POSE.md).
    rise_end_s: float = 2.9
    #: Trunk return start [s]: trunk leaves lean_angle_rad (MODEL.md [assumed]).
    trunk_return_start_s: float = 1.4
    #: Trunk return end [s]: trunk at standing_trunk_rad, 0.1 s after the shoulder arrives
    #: (MODEL.md [assumed]; docs/POSE.md).
    trunk_return_end_s: float = 3.0
    #: Forward trunk lean theta3 at the end of the lean phase [rad]: MODEL.md [assumed, revised]
    #: about 35 deg (30-40) with hip flexion <= 125 deg; the trunk overshoots the reference by
    #: 6-7 deg, so the reference's 25 deg is an achieved lean of 31-32 deg and an achieved hip
    #: flexion of 120-124 deg; chosen by `fes-study pose` on the achieved flexion (docs/POSE.md).
    lean_angle_rad: float = math.radians(25.0)
    #: Seated hip position x [m] (thigh 0.50 m horizontal, shank 20 deg forward).
    seated_hip_x_m: float = 0.45 * math.sin(math.radians(20.0)) - 0.50
    #: Seated hip position y [m] (shank 0.45 m inclined 20 deg, Table IV).
    seated_hip_y_m: float = 0.45 * math.cos(math.radians(20.0))
    #: Seated trunk inclination theta3 [rad] (upright).
    seated_trunk_rad: float = 0.0
    #: Shoulder distance from the hip along the HAT [m] (MODEL.md [assumed]).
    l_sh_m: float = 0.50
    #: Standing shoulder position x [m] (above the ankle).
    standing_shoulder_x_m: float = 0.0
    #: Standing shoulder position y [m] (0.45 + 0.50 + 0.50).
    standing_shoulder_y_m: float = 1.45
    #: Standing trunk inclination theta3 [rad] (upright).
    standing_trunk_rad: float = 0.0
    #: Lean segment shape, one of LEAN_PATHS (default "arc", see module constant).
    lean_path: str = "arc"

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name == "lean_path":
                if value not in LEAN_PATHS:
                    raise ValueError(f"ReferenceParams.lean_path must be one of {LEAN_PATHS}, "
                                     f"got {value!r}")
            elif not math.isfinite(value):
                raise ValueError(f"ReferenceParams.{field.name} must be finite, got {value!r}")
        if self.l_sh_m <= 0:
            raise ValueError(f"ReferenceParams.l_sh_m must be positive, got {self.l_sh_m!r}")
        order = ("lean_start_s", "lean_end_s", "rise_start_s", "rise_end_s")
        self._check_order(order, strict=(True, False, True))
        self._check_order(("lean_end_s", "trunk_return_start_s", "trunk_return_end_s"),
                          strict=(False, True))

    def _check_order(self, names: tuple[str, ...], strict: tuple[bool, ...]) -> None:
        """Times in names must increase (strictly where strict, else non-decreasing)."""
        for (a, b), is_strict in zip(zip(names, names[1:]), strict):
            ta, tb = getattr(self, a), getattr(self, b)
            if tb < ta or (is_strict and tb == ta):
                relation = "after" if is_strict else "at or after"
                raise ValueError(f"ReferenceParams.{b} must be {relation} {a} = {ta!r} s, "
                                 f"got {tb!r}")

    def shoulder_at(self, trunk_rad: float) -> tuple[float, float]:
        """Shoulder position [m] with the hip at its seated position and HAT at trunk_rad."""
        return (self.seated_hip_x_m + self.l_sh_m * math.sin(trunk_rad),
                self.seated_hip_y_m + self.l_sh_m * math.cos(trunk_rad))


class MinJerkReference:
    """Synthetic reference of minimum-jerk segments (MODEL.md "Voluntary arm support").

    * Lean, lean_start_s..lean_end_s: trunk from seated_trunk_rad to lean_angle_rad; shoulder
      from the seated pose to seated hip + l_sh (sin lean, cos lean), the thigh still
      horizontal. With lean_path "arc" the shoulder follows the HAT turning about the seated hip
      (consistent with the rigid HAT; a straight chord would ask for a shoulder 3.8 cm closer
      to the hip mid-lean); "line" is a straight segment.
    * Rise, rise_start_s..rise_end_s: shoulder on a straight segment to the standing position.
    * Trunk return, trunk_return_start_s..trunk_return_end_s: trunk to standing_trunk_rad.
    * Constant before, between and after the segments.
    """

    def __init__(self, params: ReferenceParams | None = None) -> None:
        self.params = params if params is not None else ReferenceParams()
        p = self.params
        self._seated = p.shoulder_at(p.seated_trunk_rad)
        self._lean = p.shoulder_at(p.lean_angle_rad)
        self._standing = (p.standing_shoulder_x_m, p.standing_shoulder_y_m)

    @classmethod
    def from_initial_pose(cls, hip_x_m: float, hip_y_m: float, trunk_rad: float,
                          params: ReferenceParams | None = None) -> MinJerkReference:
        """Reference starting exactly at the plant's initial hip position [m] and theta3 [rad].

        Use the pose the plant settles to on the seat (it sinks about 1.5 cm), so that the arm
        model sees no deviation at t = 0.
        """
        base = params if params is not None else ReferenceParams()
        return cls(replace(base, seated_hip_x_m=hip_x_m, seated_hip_y_m=hip_y_m,
                           seated_trunk_rad=trunk_rad))

    def desired(self, t_s: float) -> DesiredShoulder:
        """Desired shoulder pose [m, rad] and rates [m/s, rad/s] at t_s [s]."""
        trunk, trunk_dot = self._trunk(t_s)
        x, y, x_dot, y_dot = self._shoulder(t_s)
        return DesiredShoulder(x, y, trunk, x_dot, y_dot, trunk_dot)

    def _trunk(self, t_s: float) -> tuple[float, float]:
        """theta3 [rad] and its rate [rad/s]: lean, hold, return."""
        p = self.params
        if t_s < p.trunk_return_start_s:
            s, s_dot = min_jerk(t_s, p.lean_start_s, p.lean_end_s)
            start, end = p.seated_trunk_rad, p.lean_angle_rad
        else:
            s, s_dot = min_jerk(t_s, p.trunk_return_start_s, p.trunk_return_end_s)
            start, end = p.lean_angle_rad, p.standing_trunk_rad
        return start + (end - start) * s, (end - start) * s_dot

    def _shoulder(self, t_s: float) -> tuple[float, float, float, float]:
        """Shoulder x, y [m] and rates [m/s]: lean (arc or line), hold, rise (line)."""
        p = self.params
        if t_s >= p.rise_start_s:
            s, s_dot = min_jerk(t_s, p.rise_start_s, p.rise_end_s)
            return _along(self._lean, self._standing, s, s_dot)
        s, s_dot = min_jerk(t_s, p.lean_start_s, p.lean_end_s)
        if p.lean_path == "line":
            return _along(self._seated, self._lean, s, s_dot)
        trunk = p.seated_trunk_rad + (p.lean_angle_rad - p.seated_trunk_rad) * s
        trunk_dot = (p.lean_angle_rad - p.seated_trunk_rad) * s_dot
        x, y = p.shoulder_at(trunk)
        return x, y, p.l_sh_m * math.cos(trunk) * trunk_dot, -p.l_sh_m * math.sin(trunk) * trunk_dot


def _along(start: tuple[float, float], end: tuple[float, float], s: float,
           s_dot: float) -> tuple[float, float, float, float]:
    """Point and velocity at progress s (rate s_dot [1/s]) on the segment start -> end [m]."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    return start[0] + dx * s, start[1] + dy * s, dx * s_dot, dy * s_dot


class TabulatedReference:
    """Reference from samples, e.g. a measured trajectory (load_reference_csv).

    Positions are interpolated linearly. Rates are the finite-difference derivatives at the
    samples (numpy.gradient: second-order central differences inside, first-order one-sided at
    the ends), interpolated linearly, so they are continuous inside the table. Before the first
    and after the last sample the pose is held and the rates are 0.
    """

    def __init__(self, t_s: Sequence[float], x_m: Sequence[float], y_m: Sequence[float],
                 trunk_rad: Sequence[float]) -> None:
        columns = dict(zip(CSV_COLUMNS, (t_s, x_m, y_m, trunk_rad)))
        _validate_samples(columns, [f"sample {k}" for k in range(len(t_s))])
        self._t = [float(v) for v in t_s]
        self._values = [[float(v) for v in column] for column in (x_m, y_m, trunk_rad)]
        self._rates = [np.gradient(np.asarray(column, float), np.asarray(self._t)).tolist()
                       for column in self._values]

    @property
    def t_s(self) -> tuple[float, ...]:
        """Sample times [s]."""
        return tuple(self._t)

    def desired(self, t_s: float) -> DesiredShoulder:
        """Desired shoulder pose [m, rad] and rates [m/s, rad/s] at t_s [s]."""
        t = self._t
        if t_s <= t[0]:
            return DesiredShoulder(*(v[0] for v in self._values), 0.0, 0.0, 0.0)
        if t_s >= t[-1]:
            return DesiredShoulder(*(v[-1] for v in self._values), 0.0, 0.0, 0.0)
        k = bisect_right(t, t_s) - 1
        w = (t_s - t[k]) / (t[k + 1] - t[k])
        (x, y, trunk), (x_dot, y_dot, trunk_dot) = self._values, self._rates
        return DesiredShoulder(
            x[k] + w * (x[k + 1] - x[k]), y[k] + w * (y[k + 1] - y[k]),
            trunk[k] + w * (trunk[k + 1] - trunk[k]),
            x_dot[k] + w * (x_dot[k + 1] - x_dot[k]), y_dot[k] + w * (y_dot[k + 1] - y_dot[k]),
            trunk_dot[k] + w * (trunk_dot[k + 1] - trunk_dot[k]))


def _validate_samples(columns: dict[str, Sequence[float]], labels: Sequence[str]) -> None:
    """Check equal lengths, >= 2 samples, finite values, strictly increasing t_s.

    labels[k] names sample k in messages (e.g. "line 5" of a CSV file).
    """
    lengths = {name: len(values) for name, values in columns.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"reference columns must have equal lengths, got {lengths}")
    if lengths["t_s"] < 2:
        raise ValueError(f"reference needs at least 2 samples, got {lengths['t_s']}")
    for name, values in columns.items():
        for label, value in zip(labels, values):
            if not math.isfinite(value):
                raise ValueError(f"reference {label}: {name} must be finite, got {value!r}")
    t = columns["t_s"]
    for k in range(1, len(t)):
        if not t[k] > t[k - 1]:
            raise ValueError(f"reference t_s must be strictly increasing: {labels[k]} has "
                             f"t_s={t[k]!r} after t_s={t[k - 1]!r} at {labels[k - 1]}")


def load_reference_csv(path: str | Path) -> TabulatedReference:
    """Read a reference CSV: header with CSV_COLUMNS (any order, extras ignored), then rows.

    Values in s, m, m, rad; t_s strictly increasing; all finite; >= 2 rows. Blank lines are
    skipped. Raises ValueError naming the line and column of the first problem.
    """
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        rows = [(reader.line_num, row) for row in reader if row]
    if not rows:
        raise ValueError(f"reference CSV {path}: empty, expected a header {CSV_COLUMNS}")
    header = [name.strip() for name in rows[0][1]]
    missing = [name for name in CSV_COLUMNS if name not in header]
    if missing:
        raise ValueError(f"reference CSV {path}: missing column(s) {missing}, header is {header}")
    duplicated = sorted({name for name in header if header.count(name) > 1})
    if duplicated:
        raise ValueError(f"reference CSV {path}: duplicated column(s) {duplicated}")
    index = {name: header.index(name) for name in CSV_COLUMNS}
    columns: dict[str, list[float]] = {name: [] for name in CSV_COLUMNS}
    labels = []
    for line, row in rows[1:]:
        if len(row) != len(header):
            raise ValueError(f"reference CSV {path} line {line}: {len(row)} fields, "
                             f"header has {len(header)}")
        for name in CSV_COLUMNS:
            columns[name].append(_number(row[index[name]], path, line, name))
        labels.append(f"CSV {path} line {line}")
    _validate_samples(columns, labels)
    return TabulatedReference(*(columns[name] for name in CSV_COLUMNS))


def _number(text: str, path: str | Path, line: int, column: str) -> float:
    """float(text), or ValueError naming file, line and column."""
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"reference CSV {path} line {line}: {column} = {text!r} "
                         f"is not a number") from None


def write_reference_csv(reference: Reference, path: str | Path, end_s: float = 3.5,
                        step_s: float = 0.01) -> None:
    """Sample reference at 0, step_s, ... end_s [s] and write it in the CSV_COLUMNS format."""
    n = round(end_s / step_s)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for k in range(n + 1):
            t = k * step_s
            d = reference.desired(t)
            writer.writerow([f"{v:.10g}" for v in (t, d.x_m, d.y_m, d.trunk_rad)])


def write_default_sample(path: str | Path = DEFAULT_SAMPLE_CSV) -> None:
    """Write the default MinJerkReference as the sample CSV (0..3.5 s every 10 ms)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_reference_csv(MinJerkReference(), path)


if __name__ == "__main__":
    write_default_sample()
