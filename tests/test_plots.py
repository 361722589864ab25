"""fes_sim.plots and the RunArrays fields the figures use."""
from __future__ import annotations

from dataclasses import fields, replace
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fes_controller_node.strategy import NoStimulation, OpenLoop, Stimulation  # noqa: E402
from fes_sim.metrics import RunArrays, compute_metrics  # noqa: E402
from fes_sim.plots import plot_comparison, plot_run, stick_times  # noqa: E402
from fes_sim.runner import RunConfig, run  # noqa: E402
from fes_msgs_py.shoulder import ShoulderLoad  # noqa: E402
from fes_msgs_py.stimulation import stimulation_command  # noqa: E402
from fes_plant_node.plant import Plant  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
BASE_FIELDS = [f.name for f in fields(RunArrays)][:12]
#: What compute_metrics reads: the base block plus the geometry and the body COM
METRIC_FIELDS = BASE_FIELDS + ["chain_m", "foot_m", "com_x_m"]


class FakeDeficit:
    """A strategy reporting debug moment deficits (chrelms-like) without stimulating."""

    name = "fake"

    def __init__(self, key: str):
        self.key = key

    def command(self, m):
        return Stimulation(np.zeros(5), np.zeros(5), {self.key: (m.t_s, -m.t_s, 2 * m.t_s)})


@pytest.fixture(scope="module")
def open_loop_trace():
    return run(OpenLoop(), RunConfig(2.0, 100.0))


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_MAGIC
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_extra_fields_match_the_trace(open_loop_trace):
    tr = open_loop_trace
    r = RunArrays.from_trace(tr)
    n = len(tr.outputs)
    assert r.applied_pulse_width_us.shape == (n, 5) and r.commanded_pulse_width_us.shape == (n, 5)
    assert np.array_equal(r.shoulder_force_x_n, [ld.force_x_n for ld in tr.loads])
    assert np.array_equal(r.shoulder_moment_nm, [ld.moment_nm for ld in tr.loads])
    assert np.array_equal(r.trunk_rad, [o.theta_rad[2] for o in tr.outputs])
    assert r.moment_deficit_nm is None and r.required_moment_nm is None
    # the open-loop pattern switches the gluteal channel on after its start time
    assert r.applied_pulse_width_us[0, 0] == 0 and r.applied_pulse_width_us[-1, 0] > 0


def test_body_points_reproduce_the_plant_points(open_loop_trace):
    r = RunArrays.from_trace(open_loop_trace)
    pts = r.body_points_m()
    for k in (0, len(pts) // 2, len(pts) - 1):
        o = open_loop_trace.outputs[k]
        assert np.allclose(pts[k], [(0, 0), o.knee_m, o.hip_m, o.shoulder_m], atol=1e-12)
    assert np.allclose(pts[:, 2, 1], r.hip_y_m, atol=1e-12)


#: Metrics documented as None without an optional field (F_x of the ground reaction, commands,
#: the applied stimulation, the gate's count).
OPTIONAL_METRICS = ("legs_grf_fraction_standing", "legs_grf_fraction_rising", "pw_step_max_standing_us",
                    "cocontraction_standing", "stimulation_dose_ms", "gate_rejected_commands")


def test_extra_fields_do_not_change_the_metrics(open_loop_trace):
    full = RunArrays.from_trace(open_loop_trace)
    base = RunArrays(**{name: getattr(full, name) for name in METRIC_FIELDS})
    with_all, without = compute_metrics(full, "open_loop"), compute_metrics(base, "open_loop")
    assert all(without.pop(k) is None for k in OPTIONAL_METRICS)
    assert with_all.pop("pw_step_max_standing_us") is not None and with_all.pop("legs_grf_fraction_standing") > 0
    for k in OPTIONAL_METRICS:
        with_all.pop(k, None)
    assert with_all == without


def test_without_geometry_the_geometric_metrics_are_none(open_loop_trace):
    full = RunArrays.from_trace(open_loop_trace)
    m = compute_metrics(RunArrays(**{name: getattr(full, name) for name in BASE_FIELDS}), "open_loop")
    assert m["com_behind_heel_max_m"] is None and m["upright_reached_s"] is None
    assert compute_metrics(full, "open_loop")["com_behind_heel_max_m"] > 0.0


def test_trace_debug_series_stacks_and_fills_gaps():
    from fes_sim.runner import Trace
    tr = Trace(100.0, "fake", 3)
    o = Plant().output()
    for debug in ({}, {"moment_deficit_nm": [1.0, 2.0, 3.0]}, {"other": 1}):
        tr.add(o, ShoulderLoad(), (0.0,) * 6, [0.0] * 5, stimulation_command([0.0] * 5, [0.0] * 5, 0), debug)
    s = tr.debug_series("moment_deficit_nm")
    assert s.shape == (3, 3) and np.isnan(s[0]).all() and np.isnan(s[2]).all()
    assert s[1].tolist() == [1.0, 2.0, 3.0]
    assert tr.debug_series("required_moment_nm") is None
    assert tr.deficit_nm()[1].tolist() == [1.0, 2.0, 3.0] and np.isnan(tr.deficit_nm()[[0, 2]]).all()
    with pytest.raises(IndexError):        # preallocated for 3 ticks: a 4th is refused, not grown
        tr.add(o, ShoulderLoad(), (0.0,) * 6, [0.0] * 5, stimulation_command([0.0] * 5, [0.0] * 5, 0), {})


def test_deficits_from_strategy_debug_reach_the_arrays():
    tr = run(FakeDeficit("moment_deficit_nm"), RunConfig(0.2, 100.0))
    r = RunArrays.from_trace(tr)
    assert np.allclose(r.moment_deficit_nm[:, 1], -tr.t_s)
    assert r.required_moment_nm is None


def test_stick_times_every_half_second_and_the_end():
    t = np.arange(0, 301) * 0.01       # 0 .. 3.00 s
    r = replace(RunArrays.from_trace(run(NoStimulation(), RunConfig(0.05, 100.0))), t_s=t)
    assert [round(t[k], 2) for k in stick_times(r)] == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]


def test_plot_run_writes_a_png_with_and_without_optional_data(open_loop_trace, tmp_path):
    full = RunArrays.from_trace(open_loop_trace)
    plot_run(full, tmp_path / "full.png", title="open loop")
    assert _png_size(tmp_path / "full.png") == (1300, 1700)
    # only the metric fields (e.g. fes_sim.plant_log.run_arrays_from_log): panels say "not recorded"
    bare = RunArrays(**{name: getattr(full, name) for name in BASE_FIELDS})
    svg = _svg_text(bare, tmp_path)
    assert "stimulation/applied: not recorded" in svg and "trunk inclination: not recorded" in svg
    assert "stimulation/applied: not recorded" not in _svg_text(full, tmp_path)


def _svg_text(arrays, tmp_path) -> str:
    import matplotlib
    with matplotlib.rc_context({"svg.fonttype": "none"}):     # text as text, not paths
        plot_run(arrays, tmp_path / "x.svg")
    return (tmp_path / "x.svg").read_text()


def test_plot_comparison_adds_the_moment_row_only_when_a_run_has_moments(open_loop_trace, tmp_path):
    a = RunArrays.from_trace(open_loop_trace)
    b = RunArrays.from_trace(run(NoStimulation(), RunConfig(2.0, 100.0)))
    plot_comparison([("open_loop", a), ("none", b)], tmp_path / "c3.png")
    pdmr_like = RunArrays.from_trace(run(FakeDeficit("required_moment_nm"), RunConfig(2.0, 100.0)))
    plot_comparison([("open_loop", a), ("none", b), ("fake", pdmr_like)], tmp_path / "c4.png",
                    title="with moments")
    w3, h3 = _png_size(tmp_path / "c3.png")
    w4, h4 = _png_size(tmp_path / "c4.png")
    assert w3 == w4 == 1400 and h4 == h3 + 300


def test_plot_comparison_needs_a_run(tmp_path):
    with pytest.raises(ValueError, match="at least one"):
        plot_comparison([], tmp_path / "x.png")
