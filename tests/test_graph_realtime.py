"""The graph under real-time scheduling (issue 22): ``fes-launch --rt auto`` (the default, what
every graph test now runs) schedules every node SCHED_FIFO at its priority and says so in the
summary and the bag; without CAP_SYS_NICE (``setpriv``) ``auto`` warns once and runs, ``required``
refuses with exit 2 before anything starts; a real-time node that spins is stopped by
RLIMIT_RTTIME and named, every other process of the run gone; an idle real-time node never spins.

Every launch has its own ROS_DOMAIN_ID (``launch`` / ``ros_domain`` fixtures, localhost
discovery); every child it printed is killed by pid at teardown.
"""
from __future__ import annotations

import json
import os
import re
import sys

import pytest

from fes_graph.realtime import PRIORITIES, RTTIME_SOFT_US
from fes_launch.launch import launched_children
from fes_launch.processes import pid_alive, script_argv
from test_launch_supervision import QUICK, _wait, _wait_for

#: CAP_SYS_NICE dropped (root keeps CAP_IPC_LOCK: memory still locks), rtprio limit 0.
NO_SYS_NICE = ("setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", "prlimit", "--rtprio=0")


def _launch_as(ros_domain, prefix: tuple[str, ...], *args: str):
    return ros_domain.start([*prefix, *script_argv("fes-launch", "fes_launch.launch", "--domain-id",
                                                   str(ros_domain.domain_id), *args)], name="fes-launch")


@pytest.mark.realtime      # SCHED_FIFO processes: alone, after the parallel part
def test_rt_auto_schedules_every_process_and_the_summary_and_bag_say_so(launch, tmp_path):
    summary = tmp_path / "summary.json"
    bag = tmp_path / "run.mcap"
    proc = launch("--mode", "realtime", "--rate-hz", "100", "--strategy", "pdmr", "--duration", "3",
                  "--summary-json", str(summary), "--record", str(bag), "--log-dir", str(tmp_path / "run"))
    _wait_for(proc, "graph up")
    children = launched_children(proc.output())
    running = {k: (os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority) for k, pid in children.items()}
    assert _wait(proc, 120) == 0, proc.output()[-3000:]
    assert running == {k: (os.SCHED_FIFO, PRIORITIES[k]) for k in children}, running
    assert "warning" not in proc.output()
    sched = json.loads(summary.read_text())["graph"]["scheduling"]
    assert set(sched) == {*children, "launcher"}
    for key, rec in sched.items():
        assert (rec["policy"], rec["priority"], rec["memory_locked"], rec["missing"]) == (
            "SCHED_FIFO", PRIORITIES[key], True, []), (key, rec)
        assert rec["rttime_soft_us"] == RTTIME_SOFT_US and rec["threads"] >= 1
    assert re.search(r"scheduling: launcher FIFO 40, recorder FIFO 45, plant FIFO 60, .* \(memory locked\)",
                     proc.output()), proc.output()[-2000:]
    from mcap.reader import make_reader
    with open(bag, "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    in_bag = {prog: json.loads(text) for prog, text in meta["graph.scheduling"].items()}
    assert {p: r["priority"] for p, r in in_bag.items()} == {
        "fes-launch": 40, "fes-record": 45, "fes-plant-node": 60, "fes-stimulator-driver": 58,
        "fes-controller-node": 56, "fes-arm-model-node": 52}
    assert meta["run_config"]["rt"] == "auto"


def test_rt_auto_without_cap_sys_nice_warns_once_and_runs(ros_domain, tmp_path):
    summary = tmp_path / "summary.json"
    run = tmp_path / "run"
    proc = _launch_as(ros_domain, NO_SYS_NICE, *QUICK, "--duration", "1", "--summary-json", str(summary),
                      "--log-dir", str(run), "--rt", "auto")
    assert _wait(proc, 120) == 0, proc.output()[-3000:]
    for key, prio in (("plant", 60), ("arm", 52), ("controller", 56), ("stimulator", 58)):   # each node: one line
        lines = [ln for ln in (run / f"{key}.log").read_text().splitlines() if "warning" in ln]
        assert len(lines) == 1 and f"real-time scheduling (priority {prio}) incomplete, running SCHED_OTHER" \
            in lines[0] and "missing CAP_SYS_NICE or an rtprio limit >= " in lines[0], (key, lines)
    warnings = [ln for ln in proc.output().splitlines() if "warning" in ln]
    assert warnings == ["fes-launch: warning: --rt auto: real-time scheduling not available, missing CAP_SYS_NICE "
                        "or an rtprio limit >= 60 (rtprio limit 0): the graph runs on the default scheduler "
                        "(docs/REALTIME.md)"], warnings
    s = json.loads(summary.read_text())
    assert s["graph"]["ticks"] == 50                                 # the whole run, on SCHED_OTHER
    assert {r["policy"] for r in s["graph"]["scheduling"].values()} == {"SCHED_OTHER"}
    assert len(s["graph"]["scheduling"]) == 5
    assert all(r["missing"][0].startswith("CAP_SYS_NICE") for r in s["graph"]["scheduling"].values())


def test_rt_required_without_cap_sys_nice_refuses_before_anything_starts(ros_domain, tmp_path):
    proc = _launch_as(ros_domain, NO_SYS_NICE, *QUICK, "--duration", "1", "--rt", "required")
    assert _wait(proc, 60) == 2, proc.output()[-3000:]
    out = proc.output().strip().splitlines()
    assert out == ["fes-launch: error: --rt required: missing CAP_SYS_NICE or an rtprio limit >= 60 (rtprio limit 0) "
                   "(docs/REALTIME.md)"], out
    assert launched_children(proc.output()) == {}


#: Injected into the controller only (PYTHONPATH): once its threads are SCHED_FIFO, one of them
#: runs a regular expression of exponential cost, which holds the GIL and never blocks.
_SPINNER_SITE = '''
import os, sys, threading, time
if any("fes_controller_node" in a or a.endswith("fes-controller-node") for a in sys.argv[:2]):
    def _spin():
        while os.sched_getscheduler(0) != os.SCHED_FIFO:
            time.sleep(0.01)
        import re
        re.match(r"(a+)+$", "a" * 64 + "b")
    threading.Thread(target=_spin, daemon=True).start()
'''


@pytest.mark.realtime      # SCHED_FIFO processes: alone, after the parallel part
def test_a_spinning_realtime_node_is_stopped_by_rlimit_rttime_and_named(ros_domain, tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_SPINNER_SITE)
    env = {"PYTHONPATH": f"{site}{os.pathsep}{ros_domain.env.get('PYTHONPATH', '')}"}
    proc = ros_domain.start(script_argv("fes-launch", "fes_launch.launch", "--domain-id", str(ros_domain.domain_id),
                                        *QUICK, "--duration", "30", "--log-dir", str(tmp_path / "run")),
                            name="fes-launch", extra_env=env)
    assert _wait(proc, 120) == 1, proc.output()[-3000:]
    out = proc.output()
    children = launched_children(out)
    m = re.search(r"fes-launch: error: controller \(pid (\d+)\) died: killed by SIGXCPU: RLIMIT_RTTIME, it ran "
                  r"(\d+) ms at real-time priority (\d+) without blocking", out)
    assert m, out[-3000:]
    assert (int(m.group(1)), int(m.group(2)), int(m.group(3))) == (children["controller"], 250, 56)
    assert [k for k, pid in children.items() if pid_alive(pid)] == []
    assert "run finished" not in out


_IDLE = """
import json, resource, sys, time
import rclpy
from rclpy.signals import SignalHandlerOptions
import fes_graph.spin as spin
from fes_graph.main import schedule
spin.MAX_WAIT_S = 0.05            # the workaround's re-call every 50 ms instead of every 60 s
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("idle_rt_probe")
ex = spin.make_executor("events")
ex.add_node(node)
sched = schedule("idle-probe", 50)
cpu0, t0 = time.process_time(), time.monotonic()
with spin.StopSignals() as stop:
    stop.spin(ex, timeout_sec=3.0)
print(json.dumps({"policy": sched.policy, "cpu_s": time.process_time() - cpu0, "wall_s": time.monotonic() - t0}))
ex.shutdown()
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.realtime      # SCHED_FIFO processes: alone, after the parallel part
def test_the_events_executor_workaround_never_spins_at_realtime_priority(ros_domain):
    """StopSignals.spin on the EventsExecutor, nothing to do, SCHED_FIFO under the RTTIME guard,
    the per-call timeout shortened to 50 ms (60 calls in 3 s): it sleeps (the guard would kill a
    spin after 250 ms) and its CPU stays a small fraction of the wall time."""
    proc = ros_domain.start(["timeout", "-s", "KILL", "60", sys.executable, "-c", _IDLE], name="idle")
    assert proc.wait(90) == 0, proc.output()[-3000:]
    r = json.loads([ln for ln in proc.output().splitlines() if ln.startswith("{")][0])
    assert r["policy"] == "SCHED_FIFO" and r["wall_s"] >= 3.0
    assert r["cpu_s"] < 0.1 * r["wall_s"], r                   # every thread of the process; a spin is 1.0


def test_bad_cpu_affinity_is_refused(launch):
    proc = launch(*QUICK, "--duration", "1", "--cpu-affinity", "999")
    assert _wait(proc, 60) == 2
    assert proc.output().strip().splitlines()[-1].startswith("fes-launch: error: --cpu-affinity: cpu affinity "
                                                              "'999': CPUs must be among")


def test_fes_rt_is_the_default_of_rt_and_a_bad_one_is_refused(launch):
    """$FES_RT gives --rt its default (a bad value: exit 2 naming the choices, nothing started); a
    given --rt wins over it (the run gets as far as the next check, the patient)."""
    proc = launch(*QUICK, "--duration", "1", extra_env={"FES_RT": "always"})
    assert _wait(proc, 60) == 2
    assert proc.output().strip().splitlines() == [
        "fes-launch: error: --rt: FES_RT 'always': must be one of auto, off, required"], proc.output()
    proc = launch(*QUICK, "--duration", "1", "--rt", "off", "--patient", "nobody", extra_env={"FES_RT": "always"})
    assert _wait(proc, 60) == 2
    last = proc.output().strip().splitlines()[-1]
    assert last.startswith("fes-launch: error: ") and "nobody" in last and "FES_RT" not in last, last
    assert launched_children(proc.output()) == {}


def _children_of(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (FileNotFoundError, ProcessLookupError, IndexError):
                continue
    return out


def _dma_latency_us() -> int:
    import struct
    with open("/dev/cpu_dma_latency", "rb") as fh:
        return struct.unpack("i", fh.read(4))[0]


def test_keep_awake_holds_what_it_says_while_the_run_lasts(launch, tmp_path):
    """idle-spinners: one SCHED_IDLE child per CPU while the run lasts, none after it;
    dma-latency: the PM QoS request reads 0 µs during the run, and is released after it."""
    cpus = sorted(os.sched_getaffinity(0))
    before = _dma_latency_us()
    for how in ("idle-spinners", "dma-latency"):
        proc = launch("--mode", "realtime", "--rate-hz", "100", "--strategy", "none", "--duration", "3",
                      "--keep-awake", how, "--log-dir", str(tmp_path / how))
        _wait_for(proc, "graph up")
        nodes = set(launched_children(proc.output()).values())
        spinners = [p for p in _children_of(proc.pid) if p not in nodes]
        policies = sorted(os.sched_getscheduler(p) for p in spinners)
        held = _dma_latency_us()
        assert _wait(proc, 120) == 0, proc.output()[-3000:]
        if how == "idle-spinners":
            assert f"keep-awake: {len(cpus)} SCHED_IDLE spinners on CPU {','.join(map(str, cpus))}" in proc.output()
            assert policies == [os.SCHED_IDLE] * len(cpus), policies
            assert not any(pid_alive(p) for p in spinners)
        else:
            assert "keep-awake: /dev/cpu_dma_latency held at 0 us" in proc.output()
            assert spinners == [] and held == 0
            assert _dma_latency_us() == before != 0
