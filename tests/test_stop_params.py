"""What fes-launch and the tools refuse before anything starts (issue 23, items 5 and 9): the
parameters fes-launch sets itself, unsafe values, a binary params file, a FIFO as key file or
params file, a domain id out of range, a key file others can read; and what a node keeps of one
huge rejected message.  Each refusal: exit 2 and one line naming it, nothing started.

Launches go through conftest's ``launch`` fixture, nodes run alone through ``ros_domain``.
"""
from __future__ import annotations

import json
import os
import subprocess
import time

import pytest

from fes_launch.launch import LAUNCHER_OWNED, Launch, LaunchError, build_parser, launched_children
from fes_launch.processes import script_argv

from test_launch_supervision import QUICK, _errors, _wait, _yaml

#: (file name, params file text, what the one error line says after "params file <file>: ")
_REFUSED = [
    ("owned.yaml", "controller:\n  ros__parameters:\n    use_sim_time: false\n"
     "stimulator_driver:\n  ros__parameters:\n    estop_state_file: /tmp/elsewhere.estop\n"
     "    auth_key_file: /tmp/other.key\n",
     "launcher-owned parameters are refused (fes-launch sets them from its options and the run directory): "
     "controller: use_sim_time; stimulator_driver: auth_key_file, estop_state_file"),
    ("rate.yaml", "plant:\n  ros__parameters:\n    rate_hz: 10.0\n    duration_s: 60.0\n",
     "launcher-owned parameters are refused (fes-launch sets them from its options and the run directory): "
     "plant: duration_s, rate_hz"),
    ("wildcard_clock.yaml", "/**:\n  ros__parameters:\n    use_sim_time: true\n",
     "launcher-owned parameters are refused (fes-launch sets them from its options and the run directory): "
     "plant: use_sim_time; arm_model: use_sim_time; controller: use_sim_time; stimulator_driver: use_sim_time"),
    ("watchdog.yaml", "stimulator_driver:\n  ros__parameters:\n    watchdog_s: 10.0\n",
     "stimulator_driver: watchdog_s 10 s is refused: at most 0.5 s without a command before the ramp down"),
    ("age.yaml", "stimulator_driver:\n  ros__parameters:\n    max_command_age_s: 10.0\n",
     "stimulator_driver: parameter max_command_age_s: expected float in [0.001, 0.5]"),
    ("device.yaml", "plant:\n  ros__parameters:\n    device_timeout_s: 60.0\n",
     "plant: parameter device_timeout_s: expected float in [0.01, 2]"),
]


def test_launcher_owned_and_unsafe_params_are_refused_naming_each(launch, tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff")
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    cases = [(_yaml(tmp_path, name, text), f"params file {tmp_path / name}: {needle}") for name, text, needle in _REFUSED]
    cases += [(binary, f"params file {binary}: not a text file: byte 0x89 at offset 0 is not UTF-8"),
              (fifo, f"--params-file {str(fifo)!r}: not a regular file")]
    procs = [(launch(*QUICK, "--duration", "1", "--params-file", str(path)), needle) for path, needle in cases]
    for proc, needle in procs:                   # all at once: one start-up time
        code = _wait(proc, 60.0)
        out = proc.output()
        assert code == 2, out
        assert launched_children(out) == {} and "started" not in out
        errors = _errors(out)
        assert len(errors) == 1 and errors[0].startswith(f"fes-launch: error: {needle}"), (needle, errors)
        assert "Traceback" not in out


def _launch_in_process(tmp_path, *more: str) -> Launch:
    params = _yaml(tmp_path, "ok.yaml", "/**:\n  ros__parameters:\n    diagnostics_period_s: 0.5\n")
    args = build_parser().parse_args([*QUICK, "--duration", "1", "--domain-id", "7", "--params-file", str(params),
                                      "--log-dir", str(tmp_path / f"run{len(list(tmp_path.iterdir()))}"), *more])
    return Launch(args)


@pytest.mark.parametrize("more", [(), ("--record", "x.mcap"), ("--sensors", "imu")])
def test_every_parameter_fes_launch_sets_after_the_params_file_is_launcher_owned(tmp_path, more):
    launch = _launch_in_process(tmp_path, *more)
    for cmd in launch.commands():
        args = list(cmd.ros_args)
        after = args[args.index("--params-file") + 2:]         # what fes-launch decides: wins over the file
        names = {a.split(":=", 1)[0] for a in after[1::2]}
        assert after[0::2] == ["-p"] * (len(after) // 2)
        assert names <= set(LAUNCHER_OWNED[cmd.key]), (cmd.key, sorted(names - set(LAUNCHER_OWNED[cmd.key])))
        assert "use_sim_time" in LAUNCHER_OWNED[cmd.key]


def test_a_key_file_the_nodes_would_refuse_stops_fes_launch_before_anything_starts(tmp_path, monkeypatch):
    """A run directory whose file system gives the key mode 0644 (as vfat gives 0777): exit 2 at
    once, not a driver that dies after the start (exit 1)."""
    from fes_msgs_py import auth
    made = auth.new_key_file

    def readable(path):
        p = made(path)
        os.chmod(p, 0o644)
        return p

    monkeypatch.setattr(auth, "new_key_file", readable)
    with pytest.raises(LaunchError) as err:
        _launch_in_process(tmp_path)
    assert err.value.code == 2 and "mode 644 lets others read the key" in str(err.value)


def _cli(*argv: str, timeout_s: float = 60.0) -> tuple[int, str, float]:
    t0 = time.monotonic()
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s)
    return r.returncode, r.stderr + r.stdout, time.monotonic() - t0


def test_domain_id_out_of_range_is_one_line_exit_2(tmp_path):
    for prog, module, more in (("fes-launch", "fes_launch.launch", ()),
                               ("fes-stim-control", "fes_launch.stim_control", ("estop",))):
        code, out, _ = _cli(*script_argv(prog, module, "--domain-id", "999", *more))
        lines = [ln for ln in out.splitlines() if "error" in ln]
        assert code == 2 and "Traceback" not in out, out
        assert lines == [f"{prog}: error: argument --domain-id: must be a ROS_DOMAIN_ID 0..232, got '999'"], out


def test_a_fifo_as_key_file_is_refused_at_once(ros_domain, tmp_path):
    fifo = tmp_path / "key.fifo"
    os.mkfifo(fifo)
    code, out, took_s = _cli(*script_argv("fes-stim-control", "fes_launch.stim_control", "reset-estop",
                                          "--key-file", str(fifo), "--domain-id", str(ros_domain.domain_id)))
    assert code == 2 and out.strip().splitlines() == [
        f"fes-stim-control: error: auth_key_file {str(fifo)!r}: not a regular file (a key file is 64 hex "
        "characters in a file, mode 0600)"], out
    from test_stim_node_integration import start_driver
    driver = start_driver(ros_domain, f"auth_key_file:={fifo}")       # the last -p wins: the FIFO
    rc = driver.wait(60)
    lines = [ln for ln in driver.output().splitlines() if ln.startswith("fes-stimulator-driver: error:")]
    print(f"\nFIFO as key file: fes-stim-control exit {code} after {took_s:.2f} s; driver exit {rc}: {lines}")
    assert rc == 2 and len(lines) == 1 and "not a regular file" in lines[0], driver.output()[-2000:]


def test_one_huge_rejected_message_keeps_a_bounded_text():
    """A command of 200,000 channel names (about 2 MB of text in its problems): the driver's
    health values (its /diagnostics and exit record) stay a few kB; the same for a sensor input."""
    from fes_msgs_py.inputs import InputGuard, InputPolicy, StampCheck
    from fes_msgs_py.stimulation import StimulationCommand
    from fes_msgs_py.validate import KEPT_TEXT_MAX_CHARS, InputError
    from fes_stimulator.backend import SimBackend
    from fes_stimulator.driver import StimulatorDriver
    from fes_stimulator.safety import SafetyGate

    names = tuple(f"muscle_{k:06d}" for k in range(200_000))
    huge = StimulationCommand((1.0,) * len(names), (30.0,) * len(names), (10.0,) * len(names), 0, names)
    drv = StimulatorDriver(SafetyGate(), SimBackend())
    drv.activate(0)
    out = drv.on_command(huge, 1_000_000)
    assert out is not None and not out.accepted
    text_chars = sum(len(r) for r in out.reasons)
    record = json.dumps(drv.health(1_000_000).values)
    guard = InputGuard("joint_states", lambda v: 0, StampCheck.of(InputPolicy(sim_time=True)), InputPolicy(), 0)
    guard.admit(InputError(f"joint_states.name must be ['ankle'], got {list(names)!r}", "names"), 0, 0)
    print(f"\none rejected command of {len(names)} channels: reasons {text_chars} characters, health record "
          f"{len(record)} bytes; sensor rejection kept {len(guard.last_rejection or '')} characters")
    assert text_chars > 1_000_000                              # the message was huge
    assert len(record) < 10_000                                # what is kept is not
    assert len(drv.gate.status().last_rejection) <= KEPT_TEXT_MAX_CHARS + 40
    assert drv.gate.status().last_rejection.endswith(" characters)")
    assert guard.last_rejection is not None and len(guard.last_rejection) <= KEPT_TEXT_MAX_CHARS + 60


@pytest.mark.parametrize("more, js, sh", [((), 1, 1), (("--wait-for-subscribers", "2"), 3, 3),
                                          (("--wait-for-subscribers", "1", "--record", "x.mcap"), 3, 3),
                                          (("--wait-for-subscribers", "1", "--sensors", "imu"), 1, 1)])
def test_wait_for_subscribers_adds_to_what_the_plant_waits_for_on_its_state_topics(tmp_path, more, js, sh):
    """--wait-for-subscribers N: tick 0 only once N more readers are matched on joint_states and
    shoulder_state (with --sensors imu, plant/true_*: the graph's own readers there are none)."""
    plant = next(c for c in _launch_in_process(tmp_path, *more).commands() if c.key == "plant")
    args = list(plant.ros_args)
    value = dict(a.split(":=", 1) for a in args if ":=" in a)        # the last -p of a name wins, as in rcl
    assert (int(value["min_joint_states_subscribers"]), int(value["min_shoulder_state_subscribers"])) == (js, sh)


@pytest.mark.parametrize("more, wrench, applied", [((), 1, 1), (("--wait-for-publishers", "2"), 3, 3),
                                                    (("--wait-for-publishers", "1", "--sensors", "imu"), 2, 2)])
def test_wait_for_publishers_adds_to_what_the_plant_waits_for_on_its_inputs(tmp_path, more, wrench, applied):
    """--wait-for-publishers N: tick 0 only once N writers besides the arm model's and the driver's
    are matched on handle_wrench and stimulation/applied (with --sensors imu too: the arm model
    still answers, from the estimator's shoulder_state)."""
    plant = next(c for c in _launch_in_process(tmp_path, *more).commands() if c.key == "plant")
    value = dict(a.split(":=", 1) for a in plant.ros_args if ":=" in a)
    assert (int(value["min_handle_wrench_publishers"]), int(value["min_applied_publishers"])) == (wrench, applied)


@pytest.mark.parametrize("option", ["--wait-for-subscribers", "--wait-for-publishers"])
@pytest.mark.parametrize("bad", ["-1", "1.5", "x"])
def test_wait_for_refuses_what_is_not_a_count(option, bad, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([option, bad])
    assert exc.value.code == 2 and option in capsys.readouterr().err
