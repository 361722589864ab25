"""The stick figure in REP 103 (fes_msgs_py.figure), its markers (convert.stick_figure_msg,
stick_figure_update) and the ticks the plant publishes them on (timebase.starts_period)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fes_msgs_py import convert as c
from fes_msgs_py.figure import FIGURE_FRAME_ID, FigureDims, stick_figure
from fes_plant_node.params import PlantParams
from fes_plant_node.plant import Plant

P = PlantParams()
SEATED_PHI = Plant(P).output().joint_angle_rad           # the seated equilibrium at t = 0
DIMS = P.figure_dims(SEATED_PHI)
H = P.foot.ankle_height_m                                # 0.08 m
SEAT_TOP = P.seat_height_m + H                           # 0.45 cos 20 deg + 0.08 = 0.503 m


def _markers(phi):
    msg = c.stick_figure_msg(stick_figure(phi, DIMS), 20_000_000)
    return msg, {m.id: m for m in msg.markers}


def _top(m):
    return m.pose.position.z + m.scale.z / 2


def test_standing_is_upright_along_z():
    msg, ms = _markers([0.0, 0.0, 0.0])
    assert len(msg.markers) == 5 and {m.header.frame_id for m in msg.markers} == {FIGURE_FRAME_ID}
    body, stamp = c.stick_figure_from_msg(msg)
    assert stamp == 20_000_000
    # ankle, knee, hip, shoulder straight above the ankle: z = 0.08, 0.53, 1.03, 1.53 m
    np.testing.assert_allclose(body, [[0, 0, H], [0, 0, H + 0.45], [0, 0, H + 0.95], [0, 0, H + 1.45]], atol=1e-12)
    assert body[2, 2] > body[1, 2] > body[0, 2] > 0.0           # hip above knee above ankle
    # the foot: heel 5 cm behind and toes 15 cm ahead of the ankle, both on the floor
    foot = np.array([[p.x, p.y, p.z] for p in ms[c.MARKER_FOOT].points])
    np.testing.assert_allclose(foot, [[-0.05, 0, 0], [0, 0, H], [0.15, 0, 0], [-0.05, 0, 0]])
    floor = ms[c.MARKER_FLOOR]
    assert floor.type == c.Marker.CUBE and _top(floor) == pytest.approx(0.0, abs=1e-12)
    assert [m.type for m in msg.markers] == [c.Marker.LINE_STRIP, c.Marker.SPHERE_LIST, c.Marker.LINE_STRIP,
                                             c.Marker.CUBE, c.Marker.CUBE]
    joints = np.array([[p.x, p.y, p.z] for p in ms[c.MARKER_JOINTS].points])
    np.testing.assert_array_equal(joints, body)


def test_seated_hip_on_the_seat_thigh_horizontal():
    msg, ms = _markers(SEATED_PHI)
    body, _ = c.stick_figure_from_msg(msg)
    ankle, knee, hip, shoulder = body
    assert np.all(body[:, 1] == 0.0)                              # the sagittal plane is y = 0
    assert knee[2] == pytest.approx(H + 0.45 * math.cos(math.radians(20.0)), abs=1e-6)
    assert knee[0] == pytest.approx(0.45 * math.sin(math.radians(20.0)), abs=1e-6)   # knee forward
    assert SEAT_TOP - 0.02 < hip[2] < SEAT_TOP                    # sunk 1.4 cm into the seat
    assert hip[2] == pytest.approx(knee[2], abs=0.02)             # thigh horizontal
    assert hip[0] == pytest.approx(knee[0] - 0.50, abs=0.01)      # hip 0.5 m behind the knee
    assert shoulder[2] > hip[2] + 0.49                            # trunk near upright (3.6 deg back)
    seat = ms[c.MARKER_SEAT]
    assert seat.type == c.Marker.CUBE
    assert _top(seat) == pytest.approx(SEAT_TOP) and seat.pose.position.z - seat.scale.z / 2 == pytest.approx(0.0)
    lo, hi = seat.pose.position.x - seat.scale.x / 2, seat.pose.position.x + seat.scale.x / 2
    assert lo < hip[0] < hi < knee[0]                             # under the hip, behind the knee


def test_no_seat_no_seat_marker_and_bad_input():
    dims = P.with_(seat=P.seat.__class__(enabled=False)).figure_dims(SEATED_PHI)
    assert dims.seat_height_m is None
    msg = c.stick_figure_msg(stick_figure(SEATED_PHI, dims), 0)
    assert [m.id for m in msg.markers] == [c.MARKER_BODY, c.MARKER_JOINTS, c.MARKER_FOOT, c.MARKER_FLOOR]
    with pytest.raises(ValueError, match="phi_rad must be 3 finite"):
        stick_figure([0.0, math.nan, 0.0], DIMS)
    with pytest.raises(ValueError, match="ankle_height_m must be finite and > 0"):
        FigureDims((0.45, 0.5, 0.5), 0.05, 0.15, 0.0, 0.4, -0.3)
    with pytest.raises(ValueError, match="no LINE_STRIP marker with id 0"):
        c.stick_figure_from_msg(c.MarkerArray())


def test_update_moves_a_built_figure_to_a_new_pose_exactly():
    built = c.stick_figure_msg(stick_figure(SEATED_PHI, DIMS), 0)
    standing = [0.0, 0.0, 0.0]
    moved = c.stick_figure_update(built, stick_figure(standing, DIMS), 20_000_000)
    assert moved is built and moved == _markers(standing)[0]       # as if built anew, stamps included
    with pytest.raises(ValueError, match="body_m"):
        c.stick_figure_update(built, stick_figure([0.0, 0.0, 0.0], dataclasses.replace(DIMS, chain_m=(5.0, 5.0, 5.0))), 0)


def test_viewer_rate_ticks_are_decided_on_plant_time():
    from fes_msgs_py.timebase import starts_period
    every_40_ms = [k for k in range(20) if starts_period(k, 100.0, 40_000_000)]
    assert every_40_ms == [0, 4, 8, 12, 16]
    assert [k for k in range(11) if starts_period(k, 100.0, 25_000_000)] == [0, 3, 5, 8, 10]    # not a whole tick
    assert all(starts_period(k, 100.0, 0) for k in range(5))          # period 0: every tick
