"""``python -m fes_launch.ring``: start a ring of ``fes_graph.ring`` members, each its own process
on one isolated ROS domain, and print member 0's JSON line (``fes-bench ring`` runs this).

``--rt`` (as ``fes-launch --rt``, default off here: the floors as first measured) gives each
member the priority of the graph node it stands for (``RING_ROLES``: a lap of 4 is plant -> arm
model -> controller -> stimulator driver, a lap of 3 the realtime deadline path plant ->
controller -> stimulator driver; other sizes: member 0 the plant's, the others the
controller's), ``$FES_RT`` the mode; ``required`` without the privilege: exit 2.

The domain is leased (``DomainLease``) unless ``--domain-id`` gives one; discovery is localhost
only; every member is stopped by its own process group at the end, also after a failure.  The
JSON line adds ``benchmark`` ("ring"), ``executor``, ``clock`` and ``member_pids`` (all stopped
when it is printed).  Exit 0, 1 when
the ring did not complete (member 0's error), 2 for bad options.
"""
from __future__ import annotations

import argparse
import json
import sys

from fes_graph.realtime import PRIORITIES, RT_ENV, RT_MODES, missing_privileges
from fes_graph.spin import EXECUTOR_ENV, EXECUTORS, executor_name
from fes_launch.processes import DomainLease, ProcessGroup, python_module_argv, ros_env
from fes_sim.argtypes import domain_id


#: The graph node each member stands for, by ring size (see the module doc).
RING_ROLES = {3: ("plant", "controller", "stimulator"), 4: ("plant", "arm", "controller", "stimulator")}


def ring_priority(index: int, processes: int, rt: str) -> int:
    """Member index's SCHED_FIFO priority (0 with rt off)."""
    if rt == "off":
        return 0
    roles = RING_ROLES.get(processes)
    return PRIORITIES[roles[index] if roles else ("plant" if index == 0 else "controller")]


def run_ring(processes: int, laps: int, executor: str | None = None, domain_id: int | None = None,
             timeout_s: float = 60.0, clock: bool = False, rt: str = "off") -> dict:
    """Run the ring (clock: on sim time, /clock every lap); member 0's report plus benchmark,
    executor, clock and member_pids.  RuntimeError with member 0's last output if it failed."""
    chosen = executor_name(executor)
    lease = DomainLease() if domain_id is None else None
    domain = domain_id if lease is None else lease.domain_id
    assert domain is not None
    env = ros_env(domain, extra={EXECUTOR_ENV: chosen, RT_ENV: rt})
    try:
        with ProcessGroup() as group:
            def member(i: int):
                return group.start(python_module_argv("fes_graph.ring", "--index", str(i), "--processes",
                                                      str(processes), "--laps", str(laps),
                                                      "--timeout-s", repr(timeout_s), "--rt-priority",
                                                      str(ring_priority(i, processes, rt)),
                                                      *(["--clock"] if clock else [])),
                                   env=env, name=f"ring_{i}")
            others = [member(i) for i in range(1, processes)]
            first = member(0)
            code = first.wait(timeout_s + 30.0)
            pids = [p.pid for p in [first, *others]]
            output = first.output()
    finally:
        if lease is not None:
            lease.release()
    lines = [ln for ln in output.splitlines() if ln.startswith("{")]
    if code != 0 or len(lines) != 1:
        tail = "\n".join(output.strip().splitlines()[-6:])
        raise RuntimeError(f"ring member 0 exited with code {code}:\n{tail}")
    return {"benchmark": "ring", **json.loads(lines[0]), "executor": chosen, "clock": clock, "rt": rt,
            "member_pids": pids}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fes_launch.ring", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--processes", type=int, default=4, help="members (>= 2; default 4, the graph's tick)")
    ap.add_argument("--laps", type=int, default=2000, help="laps timed (>= 1; default 2000)")
    ap.add_argument("--executor", choices=EXECUTORS, default=None,
                    help=f"the members' rclpy executor (default ${EXECUTOR_ENV}, else events)")
    ap.add_argument("--clock", action="store_true",
                    help="members on sim time and /clock published every lap, as the graph in lockstep")
    ap.add_argument("--domain-id", type=domain_id, default=None, help="ROS_DOMAIN_ID (default: a free one, leased)")
    ap.add_argument("--rt", choices=RT_MODES, default="off",
                    help="members' real-time scheduling, as fes-launch --rt (default off)")
    args = ap.parse_args(argv)
    if args.processes < 2 or args.laps < 1:
        ap.error(f"needs --processes >= 2 and --laps >= 1, got {args.processes} and {args.laps}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error(f"--domain-id must be in 0..232, got {args.domain_id}")
    missing = missing_privileges(PRIORITIES["plant"]) if args.rt == "required" else ()
    if missing:
        print(f"fes_launch.ring: error: --rt required: missing {'; '.join(missing)}", file=sys.stderr)
        return 2
    try:
        result = run_ring(args.processes, args.laps, args.executor, args.domain_id, clock=args.clock, rt=args.rt)
    except RuntimeError as exc:
        print(f"fes_launch.ring: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
