"""A run whose patient falls out of the model's range, or whose integration diverges, ends early
and is reported: the plant node used to die publishing a hip angle past -pi (``joint_states``
carries |phi| <= pi), seen in a starved realtime run."""
from __future__ import annotations

import math

import numpy as np

from fes_msgs_py import convert as c
from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.stimulation import stimulation_command
from fes_plant_node.loop import PlantLoop, beyond_contract
from fes_plant_node.plant import SimulationDiverged
from fes_plant_node.tick_log import read_plant_log

#: A shoulder moment that folds the trunk onto the thighs: the hip passes -180 deg in ~0.5 s
#: (no stimulation; inside the plant's handle_wrench plausibility, |M| <= 117 N m).
FOLDING = ShoulderLoad(0.0, 0.0, 110.0)


def _lockstep_until_finished(loop: PlantLoop, load: ShoulderLoad, max_ticks: int) -> int:
    zero = [0.0] * 5
    for k in range(max_ticks):
        t = loop.stamp_ns
        loop.published(k)
        loop.on_load(load, t, k)
        loop.on_applied(stimulation_command(zero, zero, t), k)
        if loop.advance(k) is None:
            return k
    raise AssertionError(f"not finished after {max_ticks} ticks: {loop.stats()}")


def test_a_hip_folded_past_pi_ends_the_run_early_at_the_last_state_joint_states_can_carry():
    loop = PlantLoop("lockstep", 100.0, duration_s=5.0)
    k_end = _lockstep_until_finished(loop, FOLDING, 500)
    s = loop.stats()
    assert s["finished"] and 20 <= k_end <= 80, (k_end, s["ended_early"])
    assert "hip phi" in s["ended_early"] and "the patient fell" in s["ended_early"]
    assert s["ticks"] == k_end + 1 and loop.k == k_end                # the last logged tick is k_end
    hip = loop.log_arrays()["joint_angle_rad"][:, 2]
    assert np.all(np.abs(hip) <= math.pi) and hip[-1] < -math.radians(150)   # folding, still inside
    c.joint_state_msg(loop.out.joint_angle_rad, loop.out.joint_rate_rad_s, loop.stamp_ns)   # publishable
    assert loop.advance(k_end + 1) is None and loop.k == k_end         # nothing advances any more


def test_a_run_to_its_duration_has_not_ended_early():
    loop = PlantLoop("lockstep", 100.0, duration_s=0.05)
    assert _lockstep_until_finished(loop, ShoulderLoad(), 10) == 4
    assert loop.stats()["ended_early"] is None and loop.k == 5


def test_a_diverged_integration_ends_the_run_early_and_says_where(monkeypatch):
    loop = PlantLoop("realtime", 100.0)
    loop.published(0)

    def diverge(*_a):
        raise SimulationDiverged("plant diverged at t = 0.0100 s (step 3 of this tick)")

    assert loop.advance(1) is not None
    monkeypatch.setattr(loop.plant, "step", diverge)
    assert loop.advance(2) is None and loop.finished
    assert loop.stats()["ended_early"] == "plant diverged at t = 0.0100 s (step 3 of this tick)"
    assert loop.realtime_due(10**12) == 0                            # the timer has nothing left to do


def test_beyond_contract_names_the_joint_and_the_bound():
    class Out:
        t_s = 1.25
        joint_angle_rad = np.array([0.1, 0.2, -3.2])
        joint_rate_rad_s = np.zeros(3)

    assert beyond_contract(Out()).startswith("the state left the model's range at t = 1.250 s: hip phi = -3.2000 rad")
    Out.joint_angle_rad = np.array([0.1, 0.2, -3.1])
    Out.joint_rate_rad_s = np.array([0.0, math.nan, 0.0])
    assert "knee phi_dot = nan rad/s" in beyond_contract(Out())       # non-finite is outside too
    Out.joint_rate_rad_s = np.array([0.0, -100.0, 0.0])
    assert beyond_contract(Out()) == ""                               # the bounds themselves are inside


def test_the_plant_node_reports_a_fall_instead_of_dying(rclpy_context, tmp_path):
    """The rclpy shell, realtime, its load held at FOLDING: the node publishes every tick up to
    the fall, its /diagnostics turns ERROR "finished early (...)", and its log is written."""
    from rclpy.parameter import Parameter

    from fes_msgs_py.auth import new_key_file
    from fes_plant_node.node import PlantNode

    log = tmp_path / "plant.npz"
    plant = PlantNode(context=rclpy_context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("auth_key_file", value=str(new_key_file(tmp_path / "k"))),
        Parameter("log_path", value=str(log))])
    try:
        plant._publish_state()                                        # tick 0 (the node's publish path)
        plant.loop.on_load(FOLDING, plant.loop.stamp_ns, 0)
        for _ in range(500):
            plant._advance_and_publish()                              # raised InputError at the fall
            if plant.loop.finished:
                break
        level, message, values = plant._status()
        assert plant.loop.finished and level == c.DIAG_ERROR, message
        assert "finished early (the state left the model's range" in message and "hip phi" in message
        cols, stats = read_plant_log(str(log))
        assert stats["ended_early"] == plant.loop.ended_early and len(cols["t_ns"]) == stats["ticks"] > 20
    finally:
        plant.destroy_node()
