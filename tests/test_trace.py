"""fes_sim.runner.Trace: preallocated arrays sized by the run (nothing per tick retained), the
same values, bit for bit, as the per-tick records handed to it."""
from __future__ import annotations

import gc
import tracemalloc

import numpy as np

from fes_msgs_py.timebase import tick_ns, tick_seconds

from fes_controller_node.strategies import make_strategy
from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.stimulation import stimulation_command
from fes_plant_node.plant import Plant
from fes_sim.runner import TRACE_DEBUG_KEYS, RunConfig, Trace, run


def test_trace_arrays_equal_the_per_tick_records_bit_for_bit(monkeypatch):
    """The Python loop's records through Trace.add (the compiled run's Trace.adopt is held to the
    same arrays in tests/test_loop_kernel.py)."""
    seen = []
    add = Trace.add

    def spy(self, out, load, desired, commanded, applied, debug):
        seen.append((out, load, tuple(desired), np.array(commanded, dtype=float), applied, dict(debug)))
        add(self, out, load, desired, commanded, applied, debug)

    monkeypatch.setattr(Trace, "add", spy)
    tr = run(make_strategy("pdmr"), RunConfig(0.5, 100.0), compiled=False)     # the loop that calls add()
    assert len(tr.outputs) == len(tr.loads) == len(seen) == tr.capacity == 50
    for k, (out, load, desired, commanded, applied, debug) in enumerate(seen):
        o = tr.outputs[k]
        assert o.t_s == out.t_s and o.chain_m == out.chain_m and not o.state.flags.writeable
        for name in ("state", "aux", "applied_pulse_width_us", "applied_frequency_hz"):
            assert getattr(o, name).tobytes() == np.asarray(getattr(out, name)).tobytes(), (k, name)
        assert tr.loads[k] == load and tuple(tr.desired[k]) == desired
        assert tr.commanded_pw_us[k].tobytes() == commanded.tobytes()
        assert tr.applied_pw_us[k].tobytes() == np.asarray(applied.pulse_width_us, dtype=float).tobytes()
        assert tr.applied_f_hz[k].tobytes() == np.asarray(applied.frequency_hz, dtype=float).tobytes()
        assert tr.debug_series("required_moment_nm")[k].tobytes() == np.asarray(debug["required_moment_nm"]).tobytes()
    assert tr.debug_series("moment_deficit_nm") is None and "moment_deficit_nm" not in seen[0][5]
    assert tr.outputs[-1].t_s == seen[-1][0].t_s and [o.t_s for o in tr.outputs[1:3]] == [seen[1][0].t_s, seen[2][0].t_s]
    # the tick times as the nodes stamp them (not the plant's summed steps, which can differ by an ulp)
    assert np.array_equal(tr.t_s, [tick_seconds(tick_ns(k, 100.0)) for k in range(50)])


def test_trace_memory_stays_flat_over_10x_more_ticks():
    o = Plant().output()
    load, applied = ShoulderLoad(1.0, 2.0, 3.0), stimulation_command([100.0] * 5, [30.0] * 5, 0)
    debug = {key: np.ones(3) for key in TRACE_DEBUG_KEYS}
    tr = Trace(100.0, "fake", 20_000)

    def add(n: int) -> int:
        for _ in range(n):
            tr.add(o, load, (0.0,) * 6, np.ones(5), applied, debug)
        gc.collect()
        return tracemalloc.get_traced_memory()[0]

    tracemalloc.start()
    try:
        after_1x = add(2_000)
        after_10x = add(18_000)
    finally:
        tracemalloc.stop()
    # a list of per-tick objects (the old Trace) kept > 1 kB per tick: 18 MB for these ticks
    assert after_10x - after_1x < 16_000, (after_1x, after_10x)
    assert tr.n == 20_000 and tr.applied_pw_us.shape == (20_000, 5)
