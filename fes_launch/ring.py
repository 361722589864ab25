"""``python -m fes_launch.ring``: start a ring of ``fes_graph.ring`` members, each its own process
on one isolated ROS domain, and print member 0's JSON line (``fes-bench ring`` runs this).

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

from fes_graph.spin import EXECUTOR_ENV, EXECUTORS, executor_name
from fes_launch.processes import DomainLease, ProcessGroup, python_module_argv, ros_env


def run_ring(processes: int, laps: int, executor: str | None = None, domain_id: int | None = None,
             timeout_s: float = 60.0, clock: bool = False) -> dict:
    """Run the ring (clock: on sim time, /clock every lap); member 0's report plus benchmark,
    executor, clock and member_pids.  RuntimeError with member 0's last output if it failed."""
    chosen = executor_name(executor)
    lease = DomainLease() if domain_id is None else None
    domain = domain_id if lease is None else lease.domain_id
    assert domain is not None
    env = ros_env(domain, extra={EXECUTOR_ENV: chosen})
    try:
        with ProcessGroup() as group:
            def member(i: int):
                return group.start(python_module_argv("fes_graph.ring", "--index", str(i), "--processes",
                                                      str(processes), "--laps", str(laps),
                                                      "--timeout-s", repr(timeout_s),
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
    return {"benchmark": "ring", **json.loads(lines[0]), "executor": chosen, "clock": clock, "member_pids": pids}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fes_launch.ring", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--processes", type=int, default=4, help="members (>= 2; default 4, the graph's tick)")
    ap.add_argument("--laps", type=int, default=2000, help="laps timed (>= 1; default 2000)")
    ap.add_argument("--executor", choices=EXECUTORS, default=None,
                    help=f"the members' rclpy executor (default ${EXECUTOR_ENV}, else events)")
    ap.add_argument("--clock", action="store_true",
                    help="members on sim time and /clock published every lap, as the graph in lockstep")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: a free one, leased)")
    args = ap.parse_args(argv)
    if args.processes < 2 or args.laps < 1:
        ap.error(f"needs --processes >= 2 and --laps >= 1, got {args.processes} and {args.laps}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error(f"--domain-id must be in 0..232, got {args.domain_id}")
    try:
        result = run_ring(args.processes, args.laps, args.executor, args.domain_id, clock=args.clock)
    except RuntimeError as exc:
        print(f"fes_launch.ring: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
