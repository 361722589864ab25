"""``fes-stim-control``: the authorised operator's commands to a running stimulator driver.

    fes-stim-control --key-file RUN_DIR/auth.key [--domain-id N] {reset-estop,activate,deactivate}
    fes-stim-control [--domain-id N] {estop,release}

``estop`` / ``release`` publish on ``fes/estop`` (anyone may stop: no key; ``release`` alone
never resumes).  The other operations are signed with the run's key (``fes_msgs_py.auth``) and
published on ``fes/stimulator_control``; the driver's answer (its ``last_control`` in
/diagnostics) is printed.  Discovery: localhost only, as ``fes-launch``; executor:
``$FES_EXECUTOR`` (``fes_graph.spin``).

Exit codes: 0 done; 1 refused by the driver or no answer within ``--timeout``; 2 bad options
or key file.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from fes_launch.processes import ros_env

PROG = "fes-stim-control"
SIGNED = {"reset-estop": "reset_estop", "activate": "activate", "deactivate": "deactivate"}
UNSIGNED = {"estop": True, "release": False}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    ap.add_argument("operation", choices=sorted(SIGNED) + sorted(UNSIGNED))
    ap.add_argument("--key-file", default="", help="the run's key (fes-launch: <log dir>/auth.key); "
                    "required for reset-estop, activate, deactivate")
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
                    help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID or 0)")
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the driver [s]")
    return ap


#: How often the wait for a matched driver looks at the publisher's matched count [s, steady].
MATCH_CHECK_S = 0.05


class _Answers:
    """The drivers' ``last_control`` reports in /diagnostics, as they arrive, and a spin until
    ours comes (a future completed by the /diagnostics callback)."""

    def __init__(self, node) -> None:
        from fes_msgs_py import convert
        from fes_msgs_py import topics as T
        from fes_msgs_py.qos import qos_for

        self.seen: list[str] = []
        self._want: tuple[str, int, object] | None = None     # (ref, first index, future)

        def on_diag(msg) -> None:
            self.seen.extend(s.values.get("last_control", "") for s in convert.diagnostics_from_msg(msg)
                             if s.name.startswith("stimulator_driver"))
            if self._want is not None:
                ref, n, future = self._want
                hits = [s for s in self.seen[n:] if s.startswith(ref + ":")]
                if hits and not future.done():
                    future.set_result(hits[-1])

        node.create_subscription(convert.DiagnosticArray, T.DIAGNOSTICS, on_diag, qos_for(T.DIAGNOSTICS))

    def wait(self, ex, ref: str, timeout_s: float) -> str:
        """The driver's report that starts with ref ('<op> #<seq>'; '' when none came within
        timeout_s).  Periodic diagnostics repeat the last report, so the seq tells ours apart."""
        from rclpy.task import Future

        future = Future()
        self._want = (ref, len(self.seen), future)
        ex.spin_until_future_complete(future, timeout_sec=timeout_s)
        self._want = None
        return future.result() if future.done() else ""


def _wait_matched(node, pub, ex, timeout_s: float) -> bool:
    """Spin until pub has a matched subscriber (its count looked at every MATCH_CHECK_S) or timeout_s."""
    from rclpy.clock import Clock, ClockType
    from rclpy.task import Future

    future = Future()

    def check() -> None:
        if pub.get_subscription_count() > 0 and not future.done():
            future.set_result(True)

    check()
    timer = node.create_timer(MATCH_CHECK_S, check, clock=Clock(clock_type=ClockType.STEADY_TIME))
    if not future.done():
        ex.spin_until_future_complete(future, timeout_sec=timeout_s)
    node.destroy_timer(timer)
    return pub.get_subscription_count() > 0


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration

    from fes_graph.spin import make_executor

    from fes_msgs_py import auth, convert
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import qos_for

    signer = None
    if args.operation in SIGNED:
        try:
            signer = auth.Signer(auth.load_key(args.key_file), auth.CONTROL)
        except ValueError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return 2
    for k, v in ros_env(args.domain_id).items():
        if k.startswith("ROS_") or k == "AMENT_PREFIX_PATH":
            os.environ[k] = v
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    ctx = Context()
    rclpy.init(args=[PROG], context=ctx, domain_id=args.domain_id)
    try:
        node = rclpy.create_node("fes_stim_control", context=ctx)
        ex = make_executor(context=ctx)
        ex.add_node(node)
        if signer is None:
            pub = node.create_publisher(convert.Bool, T.ESTOP, qos_for(T.ESTOP))
            matched = _wait_matched(node, pub, ex, args.timeout)
            pub.publish(convert.estop_msg(UNSIGNED[args.operation]))
            pub.wait_for_all_acked(Duration(seconds=args.timeout))
            print(f"{PROG}: {args.operation} published on {T.ESTOP}"
                  + ("" if matched else " (no driver matched yet: latched for the next one)"))
            return 0
        op = SIGNED[args.operation]
        answers = _Answers(node)
        pub = node.create_publisher(convert.String, T.STIM_CONTROL, qos_for(T.STIM_CONTROL))
        if not _wait_matched(node, pub, ex, args.timeout):
            print(f"{PROG}: error: no stimulator driver on domain {args.domain_id} within {args.timeout:g} s",
                  file=sys.stderr)
            return 1
        text = auth.control_text(signer, op, time.time_ns())
        pub.publish(convert.control_msg(text))
        parsed = auth.parse_tag(auth.parse_control(text)[1])
        assert parsed is not None
        answer = answers.wait(ex, f"{op} #{parsed[0]}", args.timeout)
        print(f"{PROG}: {answer or 'no answer from the driver'}")
        return 0 if ": done:" in answer else 1
    finally:
        ctx.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
