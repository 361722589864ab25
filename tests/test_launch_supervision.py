"""fes-launch's supervision and configuration checks (issue 11): a params file is checked before
anything starts, a reused log directory is refused, a plant that crashed or was stopped from
outside, a node that hangs and fes-launch's own death are all faults, and each run gets a key.

Every launch goes through the ``launch`` fixture (own ROS_DOMAIN_ID, localhost discovery; at
teardown fes-launch is stopped and every child it printed is killed by pid); a node run alone
goes through ``ros_domain``.
"""
from __future__ import annotations

import json
import os
import re
import signal
import stat
import subprocess
import sys
import time

import pytest

from fes_launch.launch import launched_children
from fes_launch.processes import pid_alive, script_argv

#: The shortest graph run: lockstep at 50 Hz.
QUICK = ("--mode", "lockstep", "--rate-hz", "50", "--strategy", "none")


def _wait(proc, timeout_s: float) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish within {timeout_s} s; output:\n{proc.output()[-3000:]}")


def _wait_for(proc, needle: str, timeout_s: float = 90.0) -> float:
    """Wait until needle is in proc's output; returns the time it was seen [s, monotonic]."""
    deadline = time.monotonic() + timeout_s
    while needle not in proc.output():
        assert proc.running() or needle in proc.output(), proc.output()[-3000:]
        assert time.monotonic() < deadline, f"no {needle!r} within {timeout_s} s:\n{proc.output()[-3000:]}"
        time.sleep(0.02)
    return time.monotonic()


def _errors(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if "error" in ln]


def _yaml(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(text)
    return path


#: (file name, params file, what the one error line must say after "params file <file>: ")
_REFUSED = [
    ("typo.yaml", "stimulator_driver:\n  ros__parameters:\n    current_max_mA: 50\n",
     "stimulator_driver: unknown parameter 'current_max_mA' (did you mean current_max_ma?)"),
    ("watchdog.yaml", "/stimulator_driver:\n  ros__parameters:\n    watchdog_sec: 5\n",
     "stimulator_driver: unknown parameter 'watchdog_sec' (did you mean watchdog_s?)"),
    ("type.yaml", "plant:\n  ros__parameters:\n    republish_s: fast\n",
     "plant: parameter republish_s: expected float in [0.01, 60]"),
    ("range.yaml", "stimulator_driver:\n  ros__parameters:\n    watchdog_s: 50.0\n",
     "stimulator_driver: parameter watchdog_s: expected float in [0.001, 10]"),
    ("wildcard.yaml", "/**:\n  ros__parameters:\n    rate_hz: 50.0\n",
     "/**: parameter 'rate_hz' is not declared by arm_model, stimulator_driver"),
    ("node.yaml", "stimulator:\n  ros__parameters:\n    watchdog_s: 0.5\n",
     "section 'stimulator': no such node"),
    ("autostart.yaml", "stimulator_driver:\n  ros__parameters:\n    autostart: false\n",
     "stimulator_driver: autostart: false is refused: fes-launch activates the driver itself; "
     "manual activation is for a driver run alone (docs/SAFETY.md)"),
    ("period.yaml", "controller:\n  ros__parameters:\n    diagnostics_period_s: 2.0\n",
     "controller: diagnostics_period_s 2 s is more than half of --hang-timeout 3 s"),
]


def test_bad_params_files_are_refused_before_anything_starts(launch, tmp_path):
    procs = [(launch(*QUICK, "--duration", "1", "--params-file", str(_yaml(tmp_path, name, text))), name, needle)
             for name, text, needle in _REFUSED]           # all at once: one start-up time
    for proc, name, needle in procs:
        code = _wait(proc, 60.0)
        out = proc.output()
        assert code == 2, out
        assert launched_children(out) == {} and "started" not in out       # nothing was started
        errors = _errors(out)
        assert len(errors) == 1, out
        assert errors[0].startswith(f"fes-launch: error: params file {tmp_path / name}: {needle}"), errors[0]
        assert "Traceback" not in out


def test_a_taken_foxglove_port_is_refused_before_anything_starts(launch):
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = launch(*QUICK, "--duration", "1", "--foxglove", str(port))
        code = _wait(proc, 60.0)
    out = proc.output()
    assert code == 2, out
    assert launched_children(out) == {} and "started" not in out
    assert _errors(out) == [f"fes-launch: error: --foxglove {port}: cannot listen on 127.0.0.1:{port} "
                            "(Address already in use)"], out


def test_node_alone_refuses_an_undeclared_parameter(ros_domain, tmp_path):
    typo = _yaml(tmp_path, "typo.yaml", "stimulator_driver:\n  ros__parameters:\n    current_max_mA: 50\n")
    cases = [
        (("fes-stimulator-driver", "fes_stimulator.node", "--ros-args", "--params-file", str(typo)),
         "fes-stimulator-driver: error: stimulator_driver: unknown parameter 'current_max_mA' "
         "(did you mean current_max_ma?)"),
        (("fes-plant-node", "fes_plant_node.node", "--ros-args", "-p", "watchdog_sec:=5"),
         "fes-plant-node: error: plant: unknown parameter 'watchdog_sec'"),
        (("fes-controller-node", "fes_controller_node.node", "--ros-args", "-p", "rate_Hz:=50.0"),
         "fes-controller-node: error: controller: unknown parameter 'rate_Hz' (did you mean rate_hz?)"),
    ]
    procs = [(ros_domain.start(script_argv(*argv), name=argv[0]), line) for argv, line in cases]
    for proc, line in procs:
        code = proc.wait(60.0)
        out = proc.output()
        assert code == 2, out
        assert _errors(out) == [line], out


def test_rclpy_standard_parameters_are_the_ones_a_plain_node_declares(rclpy_context):
    import rclpy

    from fes_graph.params import ROS_STANDARD_PARAMS
    node = rclpy.create_node("plain", context=rclpy_context)
    try:
        assert sorted(node._parameters) == sorted(p.name for p in ROS_STANDARD_PARAMS)
        assert all(node.get_parameter(p.name).value == p.default for p in ROS_STANDARD_PARAMS)
    finally:
        node.destroy_node()


def _argv_of(pid: int) -> list[str]:
    with open(f"/proc/{pid}/cmdline", "rb") as fh:
        return fh.read().decode().split("\0")


def test_reused_log_dir_refused_then_cleaned_and_the_run_has_a_key(launch, tmp_path):
    log_dir = tmp_path / "run"
    log_dir.mkdir()
    (log_dir / "plant_ticks.npz").write_bytes(b"old")
    (log_dir / "fes-plant-node.exit.json").write_text("{}")
    proc = launch(*QUICK, "--duration", "1", "--log-dir", str(log_dir))
    assert _wait(proc, 60.0) == 2
    out = proc.output()
    assert "started" not in out and _errors(out) == [
        f"fes-launch: error: --log-dir {log_dir}: holds an earlier run (fes-plant-node.exit.json, "
        f"plant_ticks.npz); give --clean-log-dir to empty it, or another directory"], out
    assert (log_dir / "plant_ticks.npz").read_bytes() == b"old"      # refused: nothing touched

    ok = _yaml(tmp_path, "ok.yaml", "/**:\n  ros__parameters:\n"        # use_sim_time: fes-launch's (refused)
               "    start_type_description_service: true\n    diagnostics_period_s: 0.5\n"
               "stimulator_driver:\n  ros__parameters:\n    current_max_ma: 100\n    on_reject: hold\n")
    summary = tmp_path / "summary.json"
    proc = launch(*QUICK, "--duration", "1", "--log-dir", str(log_dir), "--clean-log-dir",
                  "--params-file", str(ok), "--summary-json", str(summary))
    _wait_for(proc, "started stimulator")
    children = launched_children(proc.output())
    argv = {k: _argv_of(pid) for k, pid in children.items()}   # the graph is not up yet: all alive
    key = log_dir / "auth.key"
    for k in ("plant", "arm", "controller", "stimulator"):      # the arm model signs handle_wrench
        assert f"auth_key_file:={key.resolve()}" in argv[k], argv[k]
    assert f"estop_state_file:={(log_dir / 'stimulator_driver.estop').resolve()}" in argv["stimulator"]
    assert _wait(proc, 90.0) == 0, proc.output()[-3000:]
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    assert re.fullmatch(r"[0-9a-f]{64}\n", key.read_text())
    assert json.loads(summary.read_text())["graph"]["ticks"] == 50          # 1 s at 50 Hz, all of it
    assert (log_dir / "plant_ticks.npz").read_bytes() != b"old"


@pytest.mark.parametrize("sig, how", [
    (signal.SIGKILL, "died: killed by SIGKILL before the run finished"),
    (signal.SIGTERM, "exited with code 0 on SIGTERM from outside before the run finished"),
])
def test_a_plant_that_is_killed_or_stopped_from_outside_is_a_fault(launch, tmp_path, sig, how):
    proc = launch(*QUICK, "--duration", "30", "--log-dir", str(tmp_path / "run"))
    _wait_for(proc, "graph up")
    pid = launched_children(proc.output())["plant"]
    os.kill(pid, sig)
    t0 = time.monotonic()
    detected = _wait_for(proc, "error: plant", 20.0) - t0
    code = _wait(proc, 30.0)
    done = time.monotonic() - t0
    out = proc.output()
    assert code == 1, out[-3000:]
    assert re.search(rf"fes-launch: error: plant \(pid {pid}\) {how}", out), out[-3000:]
    assert "fes-launch: run finished" not in out
    assert detected < 5.0, detected       # the SIGTERM'd plant first writes its log and exit record
    sys.stderr.write(f"\nplant {sig.name}: reported after {detected:.2f} s, fes-launch exited 1 after "
                     f"{done:.2f} s\n")


def test_a_hung_controller_is_detected_within_the_hang_timeout(launch, tmp_path):
    from fes_launch.launch import HANG_TIMEOUT_S as hang_s      # the default, 3 s
    proc = launch(*QUICK, "--duration", "30", "--log-dir", str(tmp_path / "run"))
    _wait_for(proc, "graph up")
    pid = launched_children(proc.output())["controller"]
    os.killpg(pid, signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        detected = _wait_for(proc, "hung:", 20.0) - t0
        code = _wait(proc, 30.0)
    finally:
        if pid_alive(pid):
            os.killpg(pid, signal.SIGCONT)
    out = proc.output()
    assert code == 1, out[-3000:]
    m = re.search(rf"fes-launch: error: controller \(pid {pid}\) hung: no /diagnostics for ([\d.]+) s", out)
    assert m, out[-3000:]
    # its last /diagnostics came about one period (0.5 s, plus timer jitter on a loaded machine)
    # before the SIGSTOP at most
    assert hang_s - 1.0 <= detected <= hang_s + 2.0, detected
    assert hang_s <= float(m.group(1)) <= hang_s + 2.0
    assert not pid_alive(pid)
    sys.stderr.write(f"\ncontroller SIGSTOP: hang reported after {detected:.2f} s "
                     f"(--hang-timeout {hang_s:g} s), fes-launch exited 1\n")


def test_children_die_with_a_killed_launcher(launch, tmp_path):
    proc = launch(*QUICK, "--duration", "30", "--log-dir", str(tmp_path / "run"))
    _wait_for(proc, "graph up")
    children = launched_children(proc.output())
    assert set(children) == {"plant", "arm", "controller", "stimulator"}
    os.kill(proc.pid, signal.SIGKILL)
    t0 = time.monotonic()
    while [k for k, pid in children.items() if pid_alive(pid)] and time.monotonic() - t0 < 5.0:
        time.sleep(0.02)
    gone_s = time.monotonic() - t0
    assert [k for k, pid in children.items() if pid_alive(pid)] == [], gone_s
    sys.stderr.write(f"\nfes-launch SIGKILL: its 4 children gone after {gone_s:.2f} s\n")


def test_a_graph_that_does_not_come_up_is_a_fault(launch, tmp_path):
    t0 = time.monotonic()
    proc = launch(*QUICK, "--duration", "1", "--graph-timeout", "1", "--log-dir", str(tmp_path / "run"))
    code = _wait(proc, 60.0)
    out = proc.output()
    assert code == 1, out[-3000:]
    assert len(launched_children(out)) == 4
    assert re.search(r"fes-launch: error: graph not up within 1 s: no /diagnostics from \w+", out), out[-3000:]
    assert "fes-launch: run finished" not in out
    sys.stderr.write(f"\ngraph not up (--graph-timeout 1): fes-launch exited 1 after {time.monotonic() - t0:.2f} s\n")


def test_a_node_started_with_sigint_ignored_still_stops_on_sigint(ros_domain):
    """A shell's background job inherits SIGINT ignored; run_node installs its handler anyway."""
    argv = script_argv("fes-stimulator-driver", "fes_stimulator.node", "--ros-args", "-p", "diagnostics_period_s:=0.1",
                       "-p", f"auth_key_file:={ros_domain.key_file}",
                       "-p", f"estop_state_file:={ros_domain.log_dir / 'driver.estop'}")
    proc = subprocess.Popen(argv, env=ros_domain.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 30.0
        while "ready" not in (line := proc.stdout.readline().decode()):
            assert line and time.monotonic() < deadline, "the driver never said ready"
        with open(f"/proc/{proc.pid}/status") as fh:
            caught = int(fh.read().split("SigCgt:")[1].split()[0], 16)
        assert caught & (1 << (signal.SIGINT - 1))          # its own handler, not the inherited SIG_IGN
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10.0) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)
        proc.stdout.close()


def test_keygen_writes_0600_and_never_overwrites(tmp_path, capsys):
    from fes_launch.keygen import main
    path = tmp_path / "k.key"
    assert main([str(path)]) == 0
    text = path.read_text()
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and re.fullmatch(r"[0-9a-f]{64}\n", text)
    assert main([str(path)]) == 2
    assert path.read_text() == text
    err = capsys.readouterr().err.splitlines()
    assert err == [f"fes-keygen: error: {path}: exists (a key file is never overwritten)"]


def test_expect_standing_turns_a_run_without_standing_into_exit_3(launch):
    """A 1-s run cannot stand up: exit 0 by default (a result, in the summary), 3 when asked."""
    plain = launch(*QUICK, "--duration", "1", "--strategy", "open_loop")
    assert _wait(plain, 90.0) == 0, plain.output()[-3000:]
    assert "did NOT stand up" in plain.output()
    asked = launch(*QUICK, "--duration", "1", "--strategy", "open_loop", "--expect-standing", name="expect")
    assert _wait(asked, 90.0) == 3, asked.output()[-3000:]
    assert _errors(asked.output()) == ["fes-launch: error: --expect-standing: the patient did not stand up"]
