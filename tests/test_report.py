"""fes-report: a bag of a run gives the metrics of the same run computed in-process; bad bags
give one error line and exit 2.

The bag ``tests/data/report_open_loop_50hz_3s.mcap`` is made by ``scripts/make_report_bag.py``
(real CDR from a loopback ROS graph) and carries the in-process metrics of its run as the
attachment ``inprocess_metrics.json``.
"""
from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from bags import report  # noqa: E402
from bags.reader import open_bag  # noqa: E402
from bags.writer import BagWriter  # noqa: E402
from reproducible_run import NON_FMA_TOLERANCE_RAD, host_has_fma  # noqa: E402

GOLDEN = ROOT / "tests" / "data" / "report_open_loop_50hz_3s.mcap"
REGENERATE = "regenerate the bag with `python scripts/make_report_bag.py` if the models changed"
#: The bag's arrays are the same bytes as a fresh run on every x86-64 CPU with FMA (the project's
#: machines, docs/REPRODUCIBILITY.md); without FMA glibc's libm rounds some last bits otherwise, so
#: the comparison there is relative, within what tests/test_reproducible.py measures and bounds.
RTOL_ELSEWHERE = 0.0 if host_has_fma() else NON_FMA_TOLERANCE_RAD


def _generator():
    spec = importlib.util.spec_from_file_location("make_report_bag", ROOT / "scripts" / "make_report_bag.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["AMENT_PREFIX_PATH"] = sys.prefix
    return env


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "bags.report", *map(str, args)], env=_env(),
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _main(capsys, *args) -> tuple[int, str, str]:
    try:
        code = report.main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_metrics_match(got: dict, want: dict, rel=1e-9, abs_=1e-9, keys=None, hint=""):
    """Same booleans/None/strings; floats within rel/abs (state tolerance)."""
    for key in keys if keys is not None else want:
        g, w = got[key], want[key]
        if isinstance(w, dict):
            assert_metrics_match(g, w, rel, abs_, hint=hint)
        elif isinstance(w, float) and not isinstance(w, bool):
            assert g is not None and math.isclose(g, w, rel_tol=rel, abs_tol=abs_), \
                f"{key}: report {g!r} != in-process {w!r}. {hint}"
        else:
            assert g == w, f"{key}: report {g!r} != in-process {w!r}. {hint}"


def _stored_metrics() -> dict:
    (att,) = [d for n, _, d in open_bag(GOLDEN).attachments if n == "inprocess_metrics.json"]
    return json.loads(att)


def copy_bag(dst: Path, rename=lambda t: t, keep=lambda m, k: True, retype=None) -> Path:
    """Copy GOLDEN to dst, renaming topics, keeping messages where keep(msg, k-th on its topic)."""
    src = open_bag(GOLDEN)
    w = BagWriter(dst, max_chunk_interval_s=None)
    for t in src.topics.values():
        w.add_topic(rename(t.topic), (retype or {}).get(t.topic, t.type), t.offered_qos_profiles,
                    schema_text=t.schema_text)
    w.add_metadata("run_config", {k: v if isinstance(v, str) else json.dumps(v) for k, v in src.run_config().items()})
    seen: dict[str, int] = {}
    for m in src.messages():
        k = seen.get(m.topic, 0)
        seen[m.topic] = k + 1
        if keep(m, k):
            w.write(rename(m.topic), m.data, m.log_time_ns, m.publish_time_ns)
    w.close()
    return dst


@pytest.fixture(scope="module")
def golden_run():
    return report.arrays_from_bag(open_bag(GOLDEN))


def test_cli_report_reproduces_the_stored_inprocess_metrics(tmp_path):
    r = _run(GOLDEN, "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and r.stderr == ""
    assert r.stdout.startswith("strategy open_loop: stood up")
    data = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    stored = _stored_metrics()
    assert_metrics_match(data["metrics"], stored,
                         keys=[k for k in stored if k not in ("realtime_factor", "gate_rejected_commands")])
    assert data["metrics"]["realtime_factor"] is None          # no wall time in a bag
    assert data["metrics"]["gate_rejected_commands"] is None and stored["gate_rejected_commands"] == 0  # nor a gate count
    assert data["source"]["ticks"] == 150 and data["source"]["dropped_ticks"] == 0
    assert data["source"]["reference"]["kind"] == "min_jerk_from_initial_pose"
    assert data["run_config"]["strategy"] == "open_loop"
    assert (tmp_path / "rep" / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bag_arrays_equal_a_fresh_inprocess_run_of_the_same_config(golden_run):
    gen = _generator()
    trace, _answers = gen.simulate()
    from fes_sim.metrics import RunArrays, compute_metrics
    want = RunArrays.from_trace(trace)
    got = golden_run.arrays
    assert len(got.t_s) == len(want.t_s), REGENERATE
    assert np.allclose(got.t_s, want.t_s, rtol=0, atol=1e-12)   # stamps vs the plant's clock
    for name, tol in (("joint_angle_rad", 0.0), ("shoulder_xy_m", 0.0), ("seat_force_y_n", 0.0),
                      ("ground_force_y_n", 0.0), ("shoulder_force_y_n", 0.0), ("hip_y_m", 1e-12),
                      ("desired_xy_m", 1e-12), ("desired_trunk_rad", 1e-12), ("trunk_rad", 1e-12),
                      ("shoulder_moment_nm", 0.0), ("applied_pulse_width_us", 0.0),
                      ("commanded_pulse_width_us", 0.0)):
        g, w = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        assert np.allclose(g, w, rtol=RTOL_ELSEWHERE, atol=tol), f"{name} differs by {np.max(np.abs(g - w))}. {REGENERATE}"
    assert np.array_equal(got.cop_ok, want.cop_ok)
    assert np.allclose(got.cop_x_m, want.cop_x_m, rtol=1e-12, atol=1e-12, equal_nan=True)
    m_bag = compute_metrics(got, "open_loop")
    m_run = compute_metrics(want, "open_loop")
    # the gate's rejections are counted in-process only (the bag has no count: None, fes_sim.metrics)
    assert m_bag["gate_rejected_commands"] is None and m_run["gate_rejected_commands"] == 0
    assert_metrics_match(m_bag, m_run, keys=[k for k in m_run if k not in ("realtime_factor", "gate_rejected_commands")],
                         hint=REGENERATE)


def test_the_bag_holds_real_cdr_that_rosbags_reads_back():
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    n = 0
    for m in open_bag(GOLDEN).messages(["/joint_states", "/shoulder_state", "/handle_wrench"]):
        obj = ts.deserialize_cdr(m.data, m.type)
        assert ts.serialize_cdr(obj, m.type) == m.data      # canonical wire bytes
        n += 1
    assert n == 450


@pytest.fixture
def bad_bags(tmp_path):
    data = GOLDEN.read_bytes()
    files = {"empty": b"", "random": os.urandom(3000), "truncated": data[: len(data) // 2],
             "magic_only": data[:8]}
    out = {}
    for name, content in files.items():
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(content)
        out[name] = p
    out["missing"] = tmp_path / "nope.mcap"
    return out


@pytest.mark.parametrize("kind,needle", [("empty", "empty file"), ("random", "not an MCAP"),
                                         ("truncated", "truncated"), ("magic_only", "header"),
                                         ("missing", "no such file")])
def test_unusable_bags_one_line_exit_2(bad_bags, capsys, tmp_path, kind, needle):
    code, out, err = _main(capsys, bad_bags[kind], "--out", tmp_path / "o")
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("fes-report: error:") and needle in err, err
    assert not (tmp_path / "o").exists()


def test_unusable_bag_as_a_process_has_no_traceback(bad_bags, tmp_path):
    for kind in ("empty", "truncated"):
        r = _run(bad_bags[kind], "--out", tmp_path / "o", timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


def test_allow_truncated_reports_the_readable_prefix(bad_bags, capsys, tmp_path):
    code, out, err = _main(capsys, bad_bags["truncated"], "--out", tmp_path / "o", "--allow-truncated")
    assert code == 0, err
    assert "warning: truncated bag" in err
    src = json.loads((tmp_path / "o" / "metrics.json").read_text())["source"]
    assert 2 <= src["ticks"] < 150 and src["complete"] is False


def test_missing_required_topic_exit_2(tmp_path, capsys):
    bag = copy_bag(tmp_path / "no_wrench.mcap", keep=lambda m, k: m.topic != "/handle_wrench")
    # the topic is registered but has no messages: no complete tick
    code, _, err = _main(capsys, bag, "--out", tmp_path / "o")
    assert code == 2 and "0 complete tick" in err, err
    bag2 = tmp_path / "no_seat.mcap"
    src = open_bag(GOLDEN)
    w = BagWriter(bag2, max_chunk_interval_s=None)
    for t in src.topics.values():
        if t.topic != "/plant/seat_reaction":
            w.add_topic(t.topic, t.type, t.offered_qos_profiles, schema_text=t.schema_text)
    for m in src.messages():
        if m.topic != "/plant/seat_reaction":
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    w.close()
    code, _, err = _main(capsys, bag2, "--out", tmp_path / "o")
    assert code == 2 and err.count("\n") == 1
    assert "required topic 'plant/seat_reaction' is not in the bag" in err


def test_wrong_topic_type_exit_2(tmp_path, capsys):
    bag = copy_bag(tmp_path / "retyped.mcap", retype={"/handle_wrench": "sensor_msgs/msg/JointState"})
    code, _, err = _main(capsys, bag, "--out", tmp_path / "o")
    assert code == 2 and "has type 'sensor_msgs/msg/JointState'" in err, err


def test_ticks_missing_a_required_topic_are_dropped_with_a_warning(tmp_path, capsys):
    bag = copy_bag(tmp_path / "gaps.mcap", keep=lambda m, k: not (m.topic == "/plant/seat_reaction" and k >= 140))
    code, _, err = _main(capsys, bag, "--out", tmp_path / "o")
    assert code == 0, err
    assert "10 of 150 joint_states ticks lack a required topic" in err
    data = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert data["source"]["ticks"] == 140 and data["source"]["dropped_ticks"] == 10
    assert data["metrics"]["duration_s"] == pytest.approx(2.8)


def test_namespaced_topics_and_namespace_choice(tmp_path, capsys):
    one = copy_bag(tmp_path / "ns.mcap", rename=lambda t: t if t == "/clock" else "/run1" + t)
    code, out, err = _main(capsys, one, "--out", tmp_path / "o1")
    assert code == 0, err
    got = json.loads((tmp_path / "o1" / "metrics.json").read_text())
    assert got["source"]["topics"]["joint_states"] == "/run1/joint_states"
    stored = _stored_metrics()
    assert_metrics_match(got["metrics"], stored, keys=["arm_impulse_ns", "seat_off_s", "stood_up"])

    # two graphs in one bag: ambiguous unless --namespace picks one
    src = open_bag(GOLDEN)
    both = tmp_path / "two.mcap"
    w = BagWriter(both, max_chunk_interval_s=None)
    for ns in ("/a", "/b"):
        for t in src.topics.values():
            w.add_topic(ns + t.topic, t.type, t.offered_qos_profiles, schema_text=t.schema_text)
    for m in src.messages():
        for ns in ("/a", "/b"):
            w.write(ns + m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    w.close()
    code, _, err = _main(capsys, both, "--out", tmp_path / "o2")
    assert code == 2 and "--namespace" in err and err.count("\n") == 1, err
    code, _, err = _main(capsys, both, "--out", tmp_path / "o2", "--namespace", "b")
    assert code == 0, err
    assert json.loads((tmp_path / "o2" / "metrics.json").read_text())["source"]["topics"]["handle_wrench"] \
        == "/b/handle_wrench"


def test_reference_csv_option_changes_only_the_tracking_metric(tmp_path, capsys, golden_run):
    from arm_model_node.reference import write_reference_csv
    from fes_sim.metrics import compute_metrics
    from fes_sim.runner import default_reference

    # a reference 10 cm higher than the default one
    class Shifted:
        def __init__(self, ref):
            self.ref = ref

        def desired(self, t):
            d = self.ref.desired(t)
            return d._replace(y_m=d.y_m + 0.1)
    from fes_plant_node.plant import Plant
    csv = tmp_path / "ref.csv"
    write_reference_csv(Shifted(default_reference(Plant())), csv, end_s=3.0, step_s=0.02)
    code, _, err = _main(capsys, GOLDEN, "--out", tmp_path / "o", "--reference-csv", csv)
    assert code == 0, err
    data = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert data["source"]["reference"] == {"kind": "csv", "path": str(csv), "from": "--reference-csv"}
    base = compute_metrics(golden_run.arrays, "open_loop")
    assert data["metrics"]["shoulder_tracking_rms_m"] != pytest.approx(base["shoulder_tracking_rms_m"], abs=1e-3)
    assert data["metrics"]["arm_impulse_ns"] == pytest.approx(base["arm_impulse_ns"], rel=1e-12)


def test_bad_reference_csv_and_out_file_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,shoulder_x_m\n0,1\n")
    code, _, err = _main(capsys, GOLDEN, "--out", tmp_path / "o", "--reference-csv", bad)
    assert code == 2 and "missing column" in err and err.count("\n") == 1
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = _main(capsys, GOLDEN, "--out", f)
    assert code == 2 and "not a directory" in err


def test_reference_comes_from_the_t0_pose_when_early_ticks_are_incomplete(tmp_path, golden_run):
    # a recorder that subscribed late to handle_wrench (seen with fes-launch --record)
    bag = copy_bag(tmp_path / "late.mcap", keep=lambda m, k: not (m.topic == "/handle_wrench" and k < 20))
    late = report.arrays_from_bag(open_bag(bag))
    assert late.source["ticks"] == 130 and late.source["reference"]["pose_stamp_s"] == 0.0
    assert any("first complete tick is at t = 0.4 s" in w for w in late.warnings)
    assert np.allclose(late.arrays.desired_xy_m, golden_run.arrays.desired_xy_m[20:], rtol=0, atol=1e-15)
