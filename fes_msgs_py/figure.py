"""The stick figure in 3-D (no ROS): the geometry ``plant/stick_figure`` and ``fes-report --animation`` draw.

Frame ``ground`` (:data:`FIGURE_FRAME_ID`), REP 103: origin on the floor directly under the
ankle joint, **x forward** (anterior), **y to the patient's left**, **z up** (right-handed).
The model is planar: its sagittal plane (the ankle frame of ``fes_msgs_py/joints.py``: origin at
the ankle, x anterior, y up) is the plane y = 0 of ``ground``, lifted by the ankle height::

    (x, y) [m, ankle frame]  ->  (x, 0, y + ankle_height_m) [m, ground frame]

The model's +z (out of the sagittal plane, towards a viewer who sees x to the right and y up)
is the ground frame's -y: that viewer stands at the patient's right.  The floor is z = 0, the
seat surface z = seat_height_m + ankle_height_m.

Drawn: the body chain ankle -> knee -> hip -> shoulder (shank, thigh, HAT up to the shoulder,
``SegmentParams.shoulder_m``), the foot (heel and toes on the floor, the ankle above them,
``FootParams``), the seat (a block from the floor to the seat surface, its contact point at the
seated hip) and a patch of floor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .joints import segment_from_joint

#: Frame of the stick figure's markers (REP 103: x forward, y left, z up; origin on the floor
#: under the ankle).
FIGURE_FRAME_ID = "ground"
#: The seat block around its contact point (the seated hip) [m]: behind it, in front of it, width (y).
SEAT_BEHIND_M, SEAT_AHEAD_M, SEAT_WIDTH_M = 0.10, 0.30, 0.40
#: The floor patch [m]: behind and in front of the ankle, width (y), thickness (below z = 0).
FLOOR_BEHIND_M, FLOOR_AHEAD_M, FLOOR_WIDTH_M, FLOOR_THICKNESS_M = 1.0, 1.0, 1.0, 0.01


@dataclass(frozen=True)
class FigureDims:
    """Dimensions of the drawn body [m] (a patient's ``PlantParams.figure_dims``)."""

    chain_m: tuple[float, float, float]   # shank, thigh, hip -> shoulder
    heel_m: float                         # heel behind the ankle
    toes_m: float                         # toes in front of the ankle
    ankle_height_m: float                 # ankle above the floor
    seat_height_m: float | None           # seat surface above the ankle; None: no seat
    seat_x_m: float                       # x of the seat's contact point (the seated hip), ankle frame

    def __post_init__(self) -> None:
        for name in ("heel_m", "toes_m", "ankle_height_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"FigureDims.{name} must be finite and > 0 m, got {value!r}")
        if len(self.chain_m) != 3 or not all(np.isfinite(x) and x > 0 for x in self.chain_m):
            raise ValueError(f"FigureDims.chain_m must be 3 lengths > 0 m, got {self.chain_m!r}")
        if self.seat_height_m is not None and not (np.isfinite(self.seat_height_m) and self.seat_height_m > 0):
            raise ValueError(f"FigureDims.seat_height_m must be None or > 0 m, got {self.seat_height_m!r}")
        if not np.isfinite(self.seat_x_m):
            raise ValueError(f"FigureDims.seat_x_m must be finite, got {self.seat_x_m!r}")


@dataclass(frozen=True)
class Box:
    """An axis-aligned block in the ground frame: centre and edge lengths (x, y, z) [m]."""

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]


@dataclass(frozen=True)
class StickFigure:
    """One pose in the ground frame [m]: ``body`` (4, 3) ankle, knee, hip, shoulder; ``foot``
    (4, 3) heel, ankle, toes, heel (a closed outline); the seat (None: no seat) and the floor."""

    body_m: NDArray[np.float64]
    foot_m: NDArray[np.float64]
    seat: Box | None
    floor: Box


def sagittal_points_m(phi_rad: ArrayLike, chain_m: tuple[float, float, float]) -> NDArray[np.float64]:
    """(..., 4, 2) points ankle, knee, hip, shoulder [m] in the ankle frame (x anterior, y up)
    from joint angles phi (..., 3) [rad] and the chain's lengths (shank, thigh, hip -> shoulder)."""
    theta = segment_from_joint(np.asarray(phi_rad, dtype=np.float64))
    steps = np.stack([np.sin(theta), np.cos(theta)], axis=-1) * np.asarray(chain_m)[:, None]
    zero = np.zeros(steps.shape[:-2] + (1, 2))
    return np.concatenate([zero, np.cumsum(steps, axis=-2)], axis=-2)


def to_ground(points_xy_m: ArrayLike, ankle_height_m: float) -> NDArray[np.float64]:
    """(..., 2) ankle-frame points (x anterior, y up) -> (..., 3) ground-frame points (module docstring)."""
    p = np.asarray(points_xy_m, dtype=np.float64)
    return np.stack([p[..., 0], np.zeros_like(p[..., 0]), p[..., 1] + ankle_height_m], axis=-1)


def stick_figure(phi_rad: ArrayLike, dims: FigureDims) -> StickFigure:
    """The figure of one pose phi = (ankle, knee, hip) [rad] (signs of fes_msgs_py/joints.py)."""
    phi = np.asarray(phi_rad, dtype=np.float64)
    if phi.shape != (3,) or not np.all(np.isfinite(phi)):
        raise ValueError(f"phi_rad must be 3 finite joint angles [rad], got {phi_rad!r}")
    h = dims.ankle_height_m
    body = to_ground(sagittal_points_m(phi, dims.chain_m), h)
    foot = np.array([[-dims.heel_m, 0.0, 0.0], [0.0, 0.0, h], [dims.toes_m, 0.0, 0.0], [-dims.heel_m, 0.0, 0.0]])
    seat = None
    if dims.seat_height_m is not None:
        top = dims.seat_height_m + h
        seat = Box((dims.seat_x_m + (SEAT_AHEAD_M - SEAT_BEHIND_M) / 2, 0.0, top / 2),
                   (SEAT_BEHIND_M + SEAT_AHEAD_M, SEAT_WIDTH_M, top))
    floor = Box(((FLOOR_AHEAD_M - FLOOR_BEHIND_M) / 2, 0.0, -FLOOR_THICKNESS_M / 2),
                (FLOOR_BEHIND_M + FLOOR_AHEAD_M, FLOOR_WIDTH_M, FLOOR_THICKNESS_M))
    return StickFigure(body, foot, seat, floor)
