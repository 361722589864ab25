"""Physically impossible inputs (no ROS): handle loads beyond what the arms can apply, joint rates
that do not fit the angles' change.  Refused and counted (reason ``implausible``,
``fes_msgs_py.validate``), never adopted.

The decoders' ranges (``validate``) catch unit mistakes and corrupt data; these bounds are the
patient's: a well-formed, correctly stamped message that no body could have produced.  They do
not make a lie detector: a stranger's values inside the bounds and self-consistent pass (the
signature, ``fes_msgs_py.signed``, is what refuses a stranger).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from fes_msgs_py.fieldspec import described, range_problems
from fes_msgs_py.joints import JOINTS
from fes_msgs_py.shoulder import ShoulderLoad

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Plausibility:
    """Bounds of a consumer's inputs; the defaults are the arm model's limits (``ArmParams``:
    82 N, 330 N, 78 N m, Sec. II-C of the paper) plus 50 % (raise them with the arm's)."""

    handle_force_x_max_n: float = described(123.0, "handle_wrench |F_x| above this is impossible [N] "
                                            "(ArmParams.force_x_limit_n 82 N + 50 %)", lo=0.0, hi=10000.0, lo_open=True)
    handle_force_y_max_n: float = described(495.0, "handle_wrench |F_y| above this is impossible [N] "
                                            "(ArmParams.force_y_limit_n 330 N + 50 %)", lo=0.0, hi=10000.0, lo_open=True)
    handle_moment_max_nm: float = described(117.0, "handle_wrench |M| above this is impossible [N m] "
                                            "(ArmParams.moment_limit_nm 78 N m + 50 %)", lo=0.0, hi=2000.0, lo_open=True)
    rate_tolerance_rad: float = described(0.05, "joint_states: largest |phi_k - phi_j - (t_k - t_j) (phi_dot_j + "
                                          "phi_dot_k) / 2| - (t_k - t_j) |phi_dot_k - phi_dot_j| / 2 between two "
                                          "accepted samples [rad] (the trapezoid rule and its bound for a monotonic "
                                          "rate)", lo=0.0, hi=10.0, lo_open=True)
    rate_check_max_gap_s: float = described(0.25, "joint_states: the rate check compares samples at most this far "
                                            "apart [s of stamp]", lo=0.0, hi=10.0, lo_open=True)

    def __post_init__(self) -> None:
        problems = range_problems(self)
        if problems:
            raise ValueError("; ".join(problems))

    def load_problem(self, load: ShoulderLoad) -> str | None:
        """Why a handle load is impossible (None: it is not)."""
        for name, value, limit, unit in (("F_x", load.force_x_n, self.handle_force_x_max_n, "N"),
                                         ("F_y", load.force_y_n, self.handle_force_y_max_n, "N"),
                                         ("M", load.moment_nm, self.handle_moment_max_nm, "N m")):
            if abs(value) > limit:
                return f"handle load |{name}| = {abs(value):g} {unit} beyond what the arms can apply ({limit:g} {unit})"
        return None


class JointRateCheck:
    """joint_states: do the rates fit the angles' change since the last accepted sample?

    Between accepted samples j and k with 0 < t_k - t_j <= ``rate_check_max_gap_s``, per joint:
    residual = phi_k - phi_j - dt (phi_dot_j + phi_dot_k) / 2 (the trapezoid rule); if the rate
    changes monotonically over the gap, phi_k - phi_j lies between dt phi_dot_j and dt phi_dot_k,
    so |residual| <= dt |phi_dot_k - phi_dot_j| / 2.  Refused: |residual| beyond that bound plus
    ``rate_tolerance_rad``.  A sample not newer than the last accepted (a republished tick) is not
    compared; a gap longer than the maximum starts afresh.
    """

    def __init__(self, bounds: Plausibility) -> None:
        self.tolerance_rad = bounds.rate_tolerance_rad
        self.max_gap_ns = round(bounds.rate_check_max_gap_s * NS_PER_S)
        self._last: tuple[int, tuple[float, ...], tuple[float, ...]] | None = None

    def problem(self, stamp_ns: int, angles_rad: Sequence[float], rates_rad_s: Sequence[float]) -> str | None:
        if self._last is None:
            return None
        t0, a0, r0 = self._last
        dt_ns = stamp_ns - t0
        if not 0 < dt_ns <= self.max_gap_ns:
            return None
        dt = dt_ns / NS_PER_S
        for joint, p0, p1, w0, w1 in zip(JOINTS, a0, angles_rad, r0, rates_rad_s):
            residual = (p1 - p0) - dt * (w0 + w1) / 2.0
            bound = dt * abs(w1 - w0) / 2.0 + self.tolerance_rad
            if abs(residual) > bound:
                return (f"{joint}: the angle changed {p1 - p0:+.6g} rad in {dt:g} s, the rates say "
                        f"{dt * (w0 + w1) / 2.0:+.6g} rad (off by {abs(residual):.6g} > {bound:.6g} rad)")
        return None

    def accepted(self, stamp_ns: int, angles_rad: Sequence[float], rates_rad_s: Sequence[float]) -> None:
        if self._last is None or stamp_ns > self._last[0]:
            self._last = (int(stamp_ns), tuple(map(float, angles_rad)), tuple(map(float, rates_rad_s)))


class JointStatesPlausible:
    """:class:`JointRateCheck` as an ``InputGuard`` check of decoded joint_states (items with
    ``stamp_ns``, ``angles_rad``, ``rates_rad_s``: ``fes_msgs_py.convert.JointSample``)."""

    def __init__(self, bounds: Plausibility) -> None:
        self.rates = JointRateCheck(bounds)

    def problem(self, item) -> str | None:
        return self.rates.problem(item.stamp_ns, item.angles_rad, item.rates_rad_s)

    def accepted(self, item) -> None:
        self.rates.accepted(item.stamp_ns, item.angles_rad, item.rates_rad_s)


class HandleLoadPlausible:
    """:meth:`Plausibility.load_problem` as an ``InputGuard`` check of decoded handle_wrench
    items ``(ShoulderLoad, stamp_ns)``."""

    def __init__(self, bounds: Plausibility) -> None:
        self.bounds = bounds

    def problem(self, item) -> str | None:
        return self.bounds.load_problem(item[0])

    def accepted(self, item) -> None:
        """Stateless: nothing to remember."""
