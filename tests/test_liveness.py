"""Issue 23, items 2, 7, 8: the graph keeps advancing (or fails closed, the culprit named) whatever
a stranger's stamps or floods do.

* Stamps ahead (``fes_msgs_py.inputs``): a stamp ahead of the newest one its sender can have sent
  is refused (``stamp_ahead``), in lockstep one a little ahead of the sim clock is held until
  ``/clock`` reaches it; so nothing from the future is answered and the controller's last answered
  stamp never passes the plant's tick.  At core level (every figure exact) and in live graphs.
"""
from __future__ import annotations

import numpy as np

from fes_controller_node.core import ControllerCore
from fes_controller_node.strategy import Stimulation
from fes_msgs_py import convert as c
from fes_msgs_py.inputs import MAX_HELD, InputPolicy

MS = 1_000_000
S = 1_000 * MS
TICK = 10 * MS                          # 100 Hz
WALL0 = 1_000 * S                       # realtime: the node's wall clock at stamp 0 [ns]
POS, VEL = (0.1, 1.2, -1.3), (0.0, 0.5, 0.2)


class Counting:
    """A stateful strategy: its answer depends on how often it was asked and on the knee angle."""

    name = "counting"
    uses_handle_load = False

    def __init__(self) -> None:
        self.stamps: list[float] = []

    def command(self, m) -> Stimulation:
        self.stamps.append(m.t_s)
        return Stimulation(np.full(5, 100.0 + len(self.stamps) + m.joint_angle_rad[1]), np.full(5, 30.0))


def _core(sim_time: bool) -> tuple[ControllerCore, Counting]:
    strategy = Counting()
    return ControllerCore(strategy, InputPolicy(sim_time=sim_time), start_steady_ns=0), strategy


def _joints(stamp_ns: int, knee: float = POS[1]) -> c.JointState:
    return c.joint_state_msg((POS[0], knee, POS[2]), VEL, stamp_ns)


def _feed(core: ControllerCore, stamp_ns: int, clock_ns: int, knee: float = POS[1]):
    return core.on_joints_input(c.decoded(c.joint_state_from_msg, _joints(stamp_ns, knee)), clock_ns, 0)


def test_lockstep_a_stamp_0p9_s_ahead_is_refused_and_every_tick_is_still_answered():
    core, strategy = _core(sim_time=True)
    for k in range(10):
        assert _feed(core, k * TICK, k * TICK) is not None
    assert _feed(core, 9 * TICK + 900 * MS, 9 * TICK, knee=0.0) is None      # the stranger's
    answered = [_feed(core, k * TICK, k * TICK) for k in range(10, 100)]
    assert all(cmd is not None and cmd.stamp_ns == k * TICK for k, cmd in zip(range(10, 100), answered))
    assert core.joints_in.rejected["stamp_ahead"] == 1 and core.ignored == 0 and core.answered == 100
    assert "0.9 s ahead of the newest possible" in core.joints_in.last_rejection


def test_lockstep_a_stamp_just_ahead_of_the_clock_is_held_never_answered_early():
    """Within max_stamp_ahead_s (50 ms) a stamp ahead of /clock is held; the plant's next ticks are
    answered in order (the old code answered it and then ignored every tick up to it: a stall)."""
    core, strategy = _core(sim_time=True)
    assert _feed(core, 0, 0) is not None
    assert _feed(core, 35 * MS, 0, knee=0.0) is None                    # 3.5 ticks ahead: held
    assert core.joints_in.held == 1 and core.answered == 1
    for k in (1, 2, 3):
        assert core.on_clock(k * TICK, 0) == []                         # nothing due yet
        cmd = _feed(core, k * TICK, k * TICK)
        assert cmd is not None and cmd.stamp_ns == k * TICK
    released = core.on_clock(4 * TICK, 0)                               # /clock passed it: released
    assert [cmd.stamp_ns for cmd in released] == [35 * MS]
    cmd = _feed(core, 4 * TICK, 4 * TICK)
    assert cmd is not None and cmd.stamp_ns == 4 * TICK
    assert core.ignored == 0 and core.answered == 6 and sum(core.joints_in.rejected.values()) == 0


def test_lockstep_a_tick_that_overtook_its_clock_is_answered_when_the_clock_comes():
    """The plant's own data arriving before its /clock (or a replayed bag's periodic clock) is held,
    then answered as soon as /clock comes: the same commands as in order."""
    core, _ = _core(sim_time=True)
    ref, _ = _core(sim_time=True)
    got, expected = [], []
    for k in range(20):
        expected.append(_feed(ref, k * TICK, k * TICK))
        if k % 2:
            assert _feed(core, k * TICK, (k - 1) * TICK) is None       # data before its /clock
            got += core.on_clock(k * TICK, 0)
        else:
            got.append(_feed(core, k * TICK, k * TICK))
    assert got == expected and core.joints_in.held == 10


def test_lockstep_the_held_inputs_are_bounded():
    core, _ = _core(sim_time=True)
    _feed(core, 0, 0)
    for i in range(MAX_HELD + 5):
        _feed(core, 1 + i * 1000, 0)                                    # distinct stamps, 1 us apart
    assert core.joints_in.held == MAX_HELD and core.joints_in.rejected["stamp_ahead"] == 5


def test_realtime_a_stamp_0p9_s_ahead_is_refused_and_every_tick_is_still_answered():
    core, _ = _core(sim_time=False)
    for k in range(10):
        assert _feed(core, k * TICK, WALL0 + k * TICK + MS) is not None
    assert _feed(core, 9 * TICK + 900 * MS, WALL0 + 9 * TICK + 2 * MS, knee=0.0) is None
    for k in range(10, 100):
        cmd = _feed(core, k * TICK, WALL0 + k * TICK + MS)
        assert cmd is not None and cmd.stamp_ns == k * TICK
    assert core.joints_in.rejected["stamp_ahead"] == 1 and core.ignored == 0 and core.answered == 100


def test_realtime_a_delayed_message_does_not_make_the_next_ones_look_ahead():
    """The ahead reference is the smallest offset (least delayed message): after a message 300 ms
    late, the next on-time ones (300 ms 'ahead' of an offset learned from the late one) pass."""
    core, _ = _core(sim_time=False)
    for k in range(5):
        assert _feed(core, k * TICK, WALL0 + k * TICK + MS) is not None
    assert _feed(core, 5 * TICK, WALL0 + 5 * TICK + 300 * MS) is not None        # 300 ms late
    for k in range(6, 40):
        assert _feed(core, k * TICK, WALL0 + k * TICK + MS) is not None
    assert sum(core.joints_in.rejected.values()) == 0 and core.answered == 40


def test_realtime_the_start_handshake_and_a_caught_up_burst_pass():
    """Tick 0 republished every 0.5 s for 2 s (plant time stands still), then ticks on the wall
    clock, then a late timer's burst of 5 ticks published at once: nothing refused."""
    core, _ = _core(sim_time=False)
    for i in range(5):
        assert _feed(core, 0, WALL0 + i * 500 * MS + MS) is not None         # the same stamp: cached
    lag = 2_000 * MS
    for k in range(1, 30):
        assert _feed(core, k * TICK, WALL0 + lag + k * TICK + MS) is not None
    burst_wall = WALL0 + lag + 35 * TICK                                       # 5 ticks late, at once
    for k in range(30, 35):
        assert _feed(core, k * TICK, burst_wall) is not None
    assert sum(core.joints_in.rejected.values()) == 0 and core.repeated == 4
