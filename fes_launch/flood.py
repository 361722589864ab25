"""``python -m fes_launch.flood``: a stranger flooding the graph's input topics, and the lockstep
run timed quiet and flooded back to back (``fes-bench flood`` runs ``compare``).

    python -m fes_launch.flood publish --domain-id N [--topics T ...] [--seconds S] [--wrong-key]
    python -m fes_launch.flood compare [--mode lockstep] [--rate-hz 50] [--duration 2]
                                       [--strategy pdmr] [--topics T ...] [--rt off|auto] [--wrong-key]

``publish``: one process on domain N publishing, as fast as one Python thread can, unsigned
maximum stimulation commands (500 µs, 130 mA, 50 Hz on every channel) on ``stimulation/command``
and ``stimulation/applied``, stamped at the plant's ticks of a 50 Hz run (0, 20 ms, ... 1.98 s), so
a stamp check alone does not drop them (their tag does), and a 2 kN handle load on
``handle_wrench`` (the default: the driver's and the plant's inputs) stamped half a tick off the
grid (handle_wrench is not signed before issue 23's signed inputs: one stamped at a tick would be
taken - that is an injection, not a flood); until SIGINT/SIGTERM or ``--seconds``; prints one JSON
line: the messages sent per topic and the seconds it sent them in.  ``--wrong-key``: the
stimulation messages are signed with a random key instead (each is MAC-checked, ``bad_mac``).

``compare``: leases a ROS domain, runs ``fes-launch`` (lockstep by default) once quiet and once
beside a ``publish`` process (when it floods both of the plant's inputs, the plant's tick 0 waits
for its writers: ``fes-launch --wait-for-publishers 1``), and prints one JSON line: each run's wall seconds (the plant's
``wall_s``, from the end of the start handshake), the ratio flooded / quiet, what the flood sent,
and from the flooded run's exit records the driver's and the plant's ``/diagnostics`` published
per wall second, the driver's watchdog trips and its rejected commands; the load average before
and after.  Exit 0, 1 when a run failed, 2 for bad options.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

from fes_launch.processes import DomainLease, ProcessGroup, python_module_argv, ros_env
from fes_msgs_py import topics as T

FLOOD_TOPICS: tuple[str, ...] = (T.STIM_COMMAND, T.STIM_APPLIED, T.HANDLE_WRENCH)
TICK_NS = 20_000_000                  # the stamps cycle over the first 100 ticks of a 50 Hz run


def publish(topics: tuple[str, ...], seconds: float, stop: threading.Event, wrong_key: bool = False) -> dict:
    """Flood `topics` until stop or `seconds` [wall]; the number sent per topic and the seconds.
    wrong_key: the stimulation messages carry a tag signed with a random key (each goes the whole
    way to the MAC check) instead of none."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from fes_msgs_py import auth
    from fes_msgs_py import convert as c
    from fes_msgs_py.qos import qos_for
    from fes_msgs_py.shoulder import ShoulderLoad
    from fes_msgs_py.stimulation import StimulationCommand

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)     # ours stop the loop
    node = rclpy.create_node("flood")
    pubs = {t: node.create_publisher(T.msg_type(t), t, qos_for(t)) for t in topics}
    sent = dict.fromkeys(topics, 0)
    msgs = {}
    signer = auth.Signer(os.urandom(32), auth.COMMAND) if wrong_key else None
    for k in range(100):
        stamp = k * TICK_NS
        stim = StimulationCommand.from_arrays([500.0] * 5, [50.0] * 5, [130.0] * 5, stamp)
        cmd = c.stim_command_msg(stim, auth.sign_stimulation(signer, stim, stamp) if signer else "")
        msgs[k] = {T.STIM_COMMAND: cmd, T.STIM_APPLIED: cmd,
                   T.HANDLE_WRENCH: c.shoulder_load_msg(ShoulderLoad(0.0, 2000.0, 0.0), stamp + TICK_NS // 2)}
    start = time.monotonic()
    end = start + seconds
    k = 0
    try:
        while not stop.is_set() and time.monotonic() < end:
            for t, pub in pubs.items():
                pub.publish(msgs[k][t])
                sent[t] += 1
            k = (k + 1) % 100
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return {"sent": sent, "seconds": time.monotonic() - start}


def _launch_run(domain_id: int, args: argparse.Namespace, tmp: str, name: str, *more: str) -> dict:
    """One fes-launch run (more: further fes-launch options); its summary, and the exit records of
    the driver and the plant."""
    run_dir = os.path.join(tmp, name)
    summary = os.path.join(tmp, f"{name}.json")
    argv = [sys.executable, "-m", "fes_launch.launch", "--mode", args.mode, "--rate-hz", repr(args.rate_hz),
            "--strategy", args.strategy, "--duration", repr(args.duration), "--domain-id", str(domain_id),
            "--rt", args.rt, "--log-dir", run_dir, "--summary-json", summary, *more]
    proc = subprocess.run(argv, capture_output=True, text=True)
    if proc.returncode != 0 or not os.path.exists(summary):
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-6:])
        raise RuntimeError(f"fes-launch ({name}) exited with code {proc.returncode}:\n{tail}")
    with open(summary) as f:
        graph = json.load(f)["graph"]
    records = {}
    for key, prog in (("driver", "fes-stimulator-driver"), ("plant", "fes-plant-node")):
        with open(os.path.join(run_dir, f"{prog}.exit.json")) as f:
            records[key] = json.load(f)
    return {"graph": graph, "records": records}


def _diagnostics_per_s(record: dict, wall_s: float) -> float | None:
    n = (record.get("published") or {}).get(T.DIAGNOSTICS)
    return None if n is None or not wall_s else n / wall_s


def compare(args: argparse.Namespace) -> dict:
    """The quiet run, then the flooded one, on one leased domain (see the module doc)."""
    with open("/proc/loadavg") as fh:
        load_before = float(fh.read().split()[0])
    lease = DomainLease()
    group = ProcessGroup()
    try:
        with tempfile.TemporaryDirectory(prefix="fes-flood-") as tmp:
            quiet = _launch_run(lease.domain_id, args, tmp, "quiet")
            env = ros_env(lease.domain_id)
            flood = group.start(python_module_argv("fes_launch.flood", "publish", "--domain-id", str(lease.domain_id),
                                                   "--seconds", "600", "--topics", *args.topics,
                                                   *(["--wrong-key"] if args.wrong_key else [])),
                                env=env, name="flood", log_path=os.path.join(tmp, "flood.log"))
            try:
                # tick 0 waits for the flood's writers on both of the plant's inputs, when it floods both
                plant_inputs = {T.STIM_APPLIED, T.HANDLE_WRENCH} <= set(args.topics)
                flooded = _launch_run(lease.domain_id, args, tmp, "flooded",
                                      *(("--wait-for-publishers", "1") if plant_inputs else ()))
            finally:
                flood.send_signal(signal.SIGINT)
                flood.wait(30.0)
            lines = [ln for ln in flood.output().splitlines() if ln.startswith("{")]
            done = json.loads(lines[-1]) if lines else {"sent": {}, "seconds": None}
    finally:
        group.stop_all(5.0, 2.0)
        lease.release()
    with open("/proc/loadavg") as fh:
        load_after = float(fh.read().split()[0])
    qw, fw = quiet["graph"]["wall_s"], flooded["graph"]["wall_s"]
    drv, plant = flooded["records"]["driver"], flooded["records"]["plant"]
    final = drv.get("final") or {}
    return {"benchmark": "flood", "mode": args.mode, "rate_hz": args.rate_hz, "strategy": args.strategy,
            "duration_s": args.duration, "rt": args.rt, "topics": list(args.topics), "wrong_key": args.wrong_key,
            "quiet_wall_s": qw, "flooded_wall_s": fw, "flooded_over_quiet": fw / qw if qw else None,
            "flood_sent": done["sent"],
            "flood_per_s": sum(done["sent"].values()) / done["seconds"] if done["seconds"] else None,
            "flooded_ticks": flooded["graph"]["ticks"], "flooded_republished": flooded["graph"]["republished"],
            "quiet_republished": quiet["graph"]["republished"],
            "driver_diagnostics_per_s": _diagnostics_per_s(drv, fw),
            "plant_diagnostics_per_s": _diagnostics_per_s(plant, fw),
            "driver_watchdog_trips": final.get("watchdog_trips"), "driver_auth_rejected": final.get("auth_rejected"),
            "plant_applied_rejected": flooded["graph"]["applied_rejected"],
            "loadavg": {"before": load_before, "after": load_after}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fes_launch.flood", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="which", required=True)
    p = sub.add_parser("publish", help="flood the topics on a domain")
    p.add_argument("--domain-id", type=int, required=True)
    p.add_argument("--seconds", type=float, default=60.0, help="stop after this many wall seconds (default 60)")
    c = sub.add_parser("compare", help="a lockstep run quiet, then flooded: wall seconds and their ratio")
    c.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    c.add_argument("--rate-hz", type=float, default=50.0)
    c.add_argument("--duration", type=float, default=2.0, help="simulated seconds (default 2)")
    c.add_argument("--strategy", default="pdmr")
    c.add_argument("--rt", choices=("off", "auto"), default="off",
                   help="fes-launch --rt (default off: under --rt auto the FIFO graph starves a normal-priority "
                        "flood)")
    for q in (p, c):
        q.add_argument("--wrong-key", action="store_true",
                       help="sign the stimulation messages with a random key (the MAC is computed) instead of none")
        q.add_argument("--topics", nargs="+", default=list(FLOOD_TOPICS), choices=FLOOD_TOPICS,
                       help=f"the topics flooded (default {' '.join(FLOOD_TOPICS)})")
    args = ap.parse_args(argv)
    if args.which == "publish":
        if not 0 <= args.domain_id <= 232:
            print(f"flood: --domain-id must be in 0..232, got {args.domain_id}", file=sys.stderr)
            return 2
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
        stop = threading.Event()
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda *_: stop.set())
        print(json.dumps(publish(tuple(args.topics), args.seconds, stop, args.wrong_key)), flush=True)
        return 0
    try:
        print(json.dumps(compare(args)), flush=True)
    except RuntimeError as exc:
        print(f"flood: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
