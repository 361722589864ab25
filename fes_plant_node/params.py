"""Parameters of the paraplegic-patient plant, as frozen dataclasses.

Every field names its unit in its name or its docstring and cites its source: Table II–IV of
Riener & Fuhr 1998 (Appendix II) or ../shared/spec/MODEL.md where the paper is silent
([assumed]) or garbled ([resolved]).  Validation happens on construction: a non-physical
value raises ValueError naming the field and the value.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
import math

from fes_msgs_py.channels import GROUP_CHANNEL, MUSCLE_GROUPS, N_MUSCLES  # noqa: F401 (re-exported)
from fes_msgs_py.figure import FigureDims, sagittal_points_m

#: Accepted range of PlantParams.hip_moment_arm_hold_deg [deg] (validation): between the seated
#: hip (-90 deg) and the first sign change of a hip extensor's moment arm (-134.5 deg).
HIP_HOLD_LIMITS_DEG = (-134.0, -90.0)


def _check(owner: object, *, positive: tuple[str, ...] = (), nonneg: tuple[str, ...] = ()) -> None:
    """Raise ValueError for a non-finite field, or a non-positive / negative one."""
    cls = type(owner).__name__
    for f in fields(owner):  # type: ignore[arg-type]
        value = getattr(owner, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isfinite(v):
                raise ValueError(f"{cls}.{f.name} must be finite, got {value!r}")
            if f.name in positive and not v > 0:
                raise ValueError(f"{cls}.{f.name} must be > 0, got {value!r}")
            if f.name in nonneg and not v >= 0:
                raise ValueError(f"{cls}.{f.name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class SegmentParams:
    """Three-segment half-body model (Table IV).  Order: shank, thigh, HAT."""

    length_m: tuple[float, float, float] = (0.45, 0.50, 0.80)        # Table IV
    #: COM distance from the segment's lower joint (ankle, knee, hip) [m]; Table IV,
    #: MODEL.md [assumed] "measured from the lower joint".
    com_m: tuple[float, float, float] = (0.279, 0.244, 0.469)
    mass_kg: tuple[float, float, float] = (3.5, 10.0, 23.7)           # Table IV (half body)
    inertia_kgm2: tuple[float, float, float] = (0.0476, 0.2431, 2.6967)  # Table IV, about COM
    #: Shoulder on the HAT axis, distance from the hip [m]; MODEL.md [assumed].
    shoulder_m: float = 0.50
    gravity_m_s2: float = 9.81                                          # standard gravity

    def __post_init__(self) -> None:
        _check(self, positive=("length_m", "com_m", "mass_kg", "inertia_kgm2", "shoulder_m"),
               nonneg=("gravity_m_s2",))
        for name in ("length_m", "com_m", "mass_kg", "inertia_kgm2"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"SegmentParams.{name} needs 3 values, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class MuscleGroupParams:
    """One row of Table II (F_max at 100 %, scaled by PlantParams.force_scale)."""

    t_ca_s: float
    t_fat_s: float
    fit_min: float
    f_max_n: float
    l_opt_m: float
    c_m: float
    epsilon: float
    v_max_m_s: float

    def __post_init__(self) -> None:
        _check(self, positive=("t_ca_s", "t_fat_s", "l_opt_m", "epsilon", "v_max_m_s"),
               nonneg=("fit_min", "f_max_n", "c_m"))
        if self.fit_min > 1:
            raise ValueError(f"MuscleGroupParams.fit_min must be <= 1, got {self.fit_min!r}")


def _table_ii() -> tuple[MuscleGroupParams, ...]:
    rows = (  # Table II: T_Ca, T_fat, fit_min, F_max, l_opt, C, eps, v_m
        (0.04, 18, 0.0, 1850, 0.146, 0.165, 0.4, 0.73),
        (0.04, 18, 0.0, 2370, 0.11, 0.05, 0.5, 0.54),
        (0.05, 25, 0.2, 2190, 0.121, 0.09, 0.4, 0.48),
        (0.05, 25, 0.2, 400, 0.173, 0.18, 0.2, 0.69),
        (0.03, 18, 0.0, 1000, 0.086, 0.11, 0.4, 0.51),
        (0.04, 18, 0.0, 5200, 0.086, 0.04, 0.45, 0.48),
        (0.05, 18, 0.0, 1600, 0.054, 0.06, 0.3, 0.32),
        (0.07, 40, 0.5, 3600, 0.033, 0.028, 0.5, 0.1),
        (0.06, 33, 0.3, 1100, 0.099, 0.09, 0.4, 0.36),
    )
    return tuple(MuscleGroupParams(*map(float, r)) for r in rows)


#: Moment arms (A10) as (p2, p1, p0, q): ma(phi) = p2 phi^2 + p1 phi + p0 + q exp(-2 phi^2) sin(phi),
#: phi in rad (MODEL.md [resolved]: radians, not degrees).  Indexed [group][joint], joints
#: (ankle, knee, hip); positive in the direction of the moment the muscle produces.
#: Group 5 hip p1 = 0.041 (MODEL.md [resolved]; the text reads 0.41).
_Z = (0.0, 0.0, 0.0, 0.0)
MOMENT_ARMS: tuple[tuple[tuple[float, float, float, float], ...], ...] = (
    (_Z, _Z, (0.00233, -0.00223, -0.0275, 0.0)),
    (_Z, _Z, (-0.0098, -0.0054, 0.0413, 0.0)),
    (_Z, (-0.0098, 0.021, 0.028, 0.0), (-0.020, -0.024, 0.055, 0.0)),
    (_Z, (-0.008, 0.027, 0.014, 0.0), _Z),
    (_Z, (0.0, 0.0, -0.0284, -0.058), (0.025, 0.041, -0.040, 0.0)),
    (_Z, (0.0, 0.0, -0.0250, -0.070), _Z),
    ((0.0, 0.0, 0.053, 0.0), (0.0, 0.0, 0.018, 0.0), _Z),
    ((0.0, 0.0, 0.035, 0.0), _Z, _Z),
    ((0.0, 0.013, -0.035, 0.0), _Z, _Z),
)


@dataclass(frozen=True)
class ActivationParams:
    """Muscle-independent activation parameters (Table III, MODEL.md)."""

    d_thr_us: float = 122.0          # Table III, recruitment threshold
    d_sat_us: float = 487.0          # Table III, recruitment saturation
    kappa_thr_per_us: float = 0.05   # MODEL.md [assumed], curvature at threshold (A1)
    kappa_sat_per_us: float = 0.05   # MODEL.md [assumed], curvature at saturation (A1)
    alpha_s: float = 0.1             # Table III, force-frequency shape (A2)
    beta: float = 0.6                # Table III, fatigue-frequency shape (A4)
    t_rec_s: float = 30.0            # Table III, recovery time constant (A3)
    t_delay_s: float = 0.025         # Table III, stimulation-to-activation delay

    def __post_init__(self) -> None:
        _check(self, positive=("d_sat_us", "kappa_thr_per_us", "kappa_sat_per_us", "alpha_s",
                               "t_rec_s"), nonneg=("d_thr_us", "beta", "t_delay_s"))
        if self.d_sat_us <= self.d_thr_us:
            raise ValueError(f"ActivationParams.d_sat_us ({self.d_sat_us}) must exceed d_thr_us "
                             f"({self.d_thr_us})")


@dataclass(frozen=True)
class PassiveParams:
    """Passive joint moments: viscous (A11) and elastic (A12)."""

    #: Damping (ankle, knee, hip) [N m s/rad], Table III; sign MODEL.md [resolved] (opposes motion).
    damping_nms_rad: tuple[float, float, float] = (0.6, 1.0, 2.0)
    #: Multiplies the elastic moments (A12); 0 switches them off (energy tests).
    elastic_scale: float = 1.0

    def __post_init__(self) -> None:
        _check(self, nonneg=("damping_nms_rad", "elastic_scale"))


#: Range [deg] a seated shank inclination is accepted in (validation); MODEL.md's
#: physiological range is 10-20 deg (feet placed back), the default 15 deg.
SEATED_SHANK_LIMITS_DEG = (0.0, 30.0)


@dataclass(frozen=True)
class SeatParams:
    """Seat contact at the hip (A13) and sliding (mu_ch), and the seated pose it holds."""

    enabled: bool = True
    #: Seated shank inclination theta1 [deg], + knee forward of the ankle (feet placed back):
    #: MODEL.md [assumed, revised] "seated pose", physiological range 10-20 deg, default 20 deg
    #: (chosen by `fes-study pose`, docs/POSE.md).  The thigh is horizontal when seated.
    seated_shank_deg: float = 20.0
    #: Seat surface height above the ankle [m]; None (default): the hip height of the seated
    #: pose, l_shank cos(seated_shank) (MODEL.md "Seat": seat surface at the hip).
    height_m: float | None = None
    k_y_n: float = 50.0              # (A13) 50 N (10^(60 dy) - 1)
    k_x_n: float = 500.0             # (A13) 500 N (10^(60 |dx|) - 1)
    exponent_per_m: float = 60.0     # (A13) exponent 60 per metre (base 10)
    damping_ns_m: float = 2500.0     # (A13) 2500 N s/m
    damping_growth_per_m: float = 1000.0  # (A13) 1 - exp(-1000 dy)
    mu: float = 1.0                  # mu_ch, Appendix I

    def __post_init__(self) -> None:
        _check(self, positive=("k_y_n", "k_x_n", "exponent_per_m", "damping_growth_per_m"),
               nonneg=("damping_ns_m", "mu"))
        lo, hi = SEATED_SHANK_LIMITS_DEG
        if not lo <= self.seated_shank_deg <= hi:
            raise ValueError(f"SeatParams.seated_shank_deg must be in [{lo}, {hi}] deg (feet placed "
                             f"back; physiological 10-20), got {self.seated_shank_deg!r}")
        if self.height_m is not None and not (math.isfinite(self.height_m) and self.height_m > 0):
            raise ValueError(f"SeatParams.height_m must be None or > 0 m, got {self.height_m!r}")


@dataclass(frozen=True)
class FootParams:
    """Foot geometry for the COP and sliding checks (A14, A15); MODEL.md [assumed]."""

    heel_m: float = 0.05      # heel behind the ankle [m]
    toes_m: float = 0.15      # toes in front of the ankle [m]
    ankle_height_m: float = 0.08  # ankle above the ground [m]
    mu_ground: float = 0.8    # friction coefficient feet-ground

    def __post_init__(self) -> None:
        _check(self, positive=("heel_m", "toes_m", "ankle_height_m", "mu_ground"))


@dataclass(frozen=True)
class PlantParams:
    """All parameters of the direct dynamic model (Appendix I, II)."""

    segments: SegmentParams = field(default_factory=SegmentParams)
    muscles: tuple[MuscleGroupParams, ...] = field(default_factory=_table_ii)
    moment_arms: tuple = MOMENT_ARMS
    activation: ActivationParams = field(default_factory=ActivationParams)
    passive: PassiveParams = field(default_factory=PassiveParams)
    seat: SeatParams = field(default_factory=SeatParams)
    foot: FootParams = field(default_factory=FootParams)
    #: Paraplegic force scale s_F (Appendix II: 0.45 F_max; 1.0 = able-bodied check).
    force_scale: float = 0.45
    #: Edge of the fitted range of the (A10) hip moment arms [deg] (phi_H, + extension): for
    #: phi_H below it every hip moment arm is held at its value there and the length (A8)
    #: integrates the held arm (continuous).  MODEL.md [assumed] "Range of validity of (A10)":
    #: default -115 deg, range -110 ... -125 deg (the gluteus and hamstring polynomials change
    #: sign at -134.5 and -135.4 deg).  None: the polynomials as printed at every angle.
    hip_moment_arm_hold_deg: float | None = -115.0

    def __post_init__(self) -> None:
        if len(self.muscles) != N_MUSCLES:
            raise ValueError(f"PlantParams.muscles needs {N_MUSCLES} groups, got {len(self.muscles)}")
        if len(self.moment_arms) != N_MUSCLES or any(len(r) != 3 for r in self.moment_arms):
            raise ValueError("PlantParams.moment_arms must be 9 groups x 3 joints x (p2, p1, p0, q)")
        if not (math.isfinite(self.force_scale) and self.force_scale >= 0):
            raise ValueError(f"PlantParams.force_scale must be finite and >= 0, got {self.force_scale!r}")
        hold = self.hip_moment_arm_hold_deg
        if hold is not None:
            lo, hi = HIP_HOLD_LIMITS_DEG
            if not lo <= hold <= hi:
                raise ValueError(f"PlantParams.hip_moment_arm_hold_deg must be None or in [{lo}, {hi}] deg "
                                 f"(MODEL.md: -110 ... -125), got {hold!r}")
            if any(row[2][3] != 0.0 for row in self.moment_arms):
                raise ValueError("PlantParams.hip_moment_arm_hold_deg holds polynomial hip moment arms only; "
                                 "a hip moment arm with an exp*sin term (q != 0) needs hold None")

    @property
    def seated_theta1_rad(self) -> float:
        """Seated shank angle theta1 [rad] (SeatParams.seated_shank_deg)."""
        return math.radians(self.seat.seated_shank_deg)

    @property
    def seat_height_m(self) -> float:
        """Seat surface height above the ankle [m]: SeatParams.height_m, or the hip height of
        the seated pose (shank at seated_shank_deg, thigh horizontal)."""
        if self.seat.height_m is not None:
            return self.seat.height_m
        return self.segments.length_m[0] * math.cos(self.seated_theta1_rad)

    def figure_dims(self, seated_phi_rad) -> FigureDims:
        """Dimensions of the drawn stick figure (fes_msgs_py.figure): the chain, the foot, the
        seat (None when disabled) with its contact point at the hip of the seated pose
        ``seated_phi_rad`` (ankle, knee, hip) [rad]."""
        chain = (self.segments.length_m[0], self.segments.length_m[1], self.segments.shoulder_m)
        return FigureDims(chain, self.foot.heel_m, self.foot.toes_m, self.foot.ankle_height_m,
                          self.seat_height_m if self.seat.enabled else None,
                          float(sagittal_points_m(seated_phi_rad, chain)[2, 0]))

    def with_(self, **changes) -> "PlantParams":
        """A copy with some fields replaced (validated again)."""
        return replace(self, **changes)

