"""``fes-stim-control``: the authorised operator's commands to a running stimulator driver.

    fes-stim-control --key-file RUN_DIR/auth.key [--domain-id N] {reset-estop,activate,deactivate}
    fes-stim-control [--domain-id N] {estop,release}

Only the driver's own reports count: the /diagnostics status named after its node
(``--driver-node``, default ``stimulator_driver``), not whoever subscribes to the topics.

``reset-estop`` / ``activate`` / ``deactivate`` are signed with the run's key
(``fes_msgs_py.auth``) for the driver instance's nonce (its /diagnostics ``control_nonce``: a
restarted driver has a new one, so nothing signed for an earlier one is accepted) and published
on ``fes/stimulator_control``; the driver's answer to this operation's sequence (its
``last_control``) is printed.  Without an answer within 1 s the operation is signed anew and
sent again, until ``--timeout``.

``estop`` / ``release`` publish on ``fes/estop`` (anyone may stop: no key; ``release`` alone
never resumes), again every 0.1 s until the driver's report acknowledges it (stop: latched,
input asserted; release: input released).

Discovery: localhost only, as ``fes-launch``; executor: ``$FES_EXECUTOR`` (``fes_graph.spin``).

Exit codes: 0 done / acknowledged; 1 refused by the driver, or no answer within ``--timeout``;
2 bad options or key file; 3 the e-stop (or its release) was not acknowledged within
``--timeout``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from fes_launch.processes import ros_env
from fes_sim.argtypes import domain_id, positive_float

PROG = "fes-stim-control"
SIGNED = {"reset-estop": "reset_estop", "activate": "activate", "deactivate": "deactivate"}
UNSIGNED = {"estop": True, "release": False}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1],
                                 epilog="signed operations are signed for the driver instance's nonce and resent "
                                        "(signed anew) after 1 s without its answer; estop / release are repeated "
                                        "every 0.1 s until the driver acknowledges them. Exit codes: 0 done / "
                                        "acknowledged; 1 refused, or no answer within --timeout; 2 bad options or "
                                        f"key file; {EXIT_NOT_ACKNOWLEDGED} estop / release not acknowledged "
                                        "within --timeout.")
    ap.add_argument("operation", choices=sorted(SIGNED) + sorted(UNSIGNED))
    ap.add_argument("--key-file", default="", help="the run's key (fes-launch: <log dir>/auth.key); "
                    "required for reset-estop, activate, deactivate")
    ap.add_argument("--domain-id", type=domain_id, default=os.environ.get("ROS_DOMAIN_ID", "0"),
                    help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID or 0)")
    ap.add_argument("--timeout", type=positive_float, default=5.0,
                    help="seconds to wait for the driver's answer, or its acknowledgement of the e-stop [s]")
    ap.add_argument("--driver-node", default="stimulator_driver",
                    help="the driver's node name: only its own /diagnostics count as its answer "
                         "(default stimulator_driver)")
    return ap


#: How often a wait looks again (a matched reader, a repeated e-stop) [s, steady].
CHECK_S = 0.05
#: The e-stop (or its release) is published again every ESTOP_REPEAT_S until the driver's
#: /diagnostics acknowledges it [s].
ESTOP_REPEAT_S = 0.1
#: How long one signed attempt waits for its answer before it is signed anew and sent again [s]
#: (the driver accepts an operation at most 1 s old: fes_stimulator.driver.CONTROL_MAX_AGE_S).
ANSWER_WAIT_S = 1.0
#: Exit code when the e-stop (or its release) was never acknowledged by the driver.
EXIT_NOT_ACKNOWLEDGED = 3
#: The driver's /diagnostics status name: "<node name>: stimulation safety" (fes_stimulator.node).
STATUS_SUFFIX = ": stimulation safety"


class _Driver:
    """The driver's own /diagnostics reports (the status named after its node, nothing else), and
    spins until one satisfies a condition (a future completed by the /diagnostics callback)."""

    def __init__(self, node, driver_node: str) -> None:
        from fes_msgs_py import convert
        from fes_msgs_py import topics as T
        from fes_msgs_py.qos import qos_for

        self.status_name = driver_node + STATUS_SUFFIX
        self.reports: list[dict[str, str]] = []
        self._want: tuple[object, object] | None = None     # (predicate on a report, future)

        def on_diag(msg) -> None:
            got = [s.values for s in convert.diagnostics_from_msg(msg) if s.name == self.status_name]
            self.reports.extend(got)
            if self._want is not None:
                pred, future = self._want
                hit = [r for r in got if pred(r)]
                if hit and not future.done():
                    future.set_result(hit[-1])

        node.create_subscription(convert.DiagnosticArray, T.DIAGNOSTICS, on_diag, qos_for(T.DIAGNOSTICS))

    def wait(self, ex, pred, timeout_s: float) -> dict[str, str] | None:
        """The first report from now on for which pred holds (None: none within timeout_s)."""
        from rclpy.task import Future

        future = Future()
        self._want = (pred, future)
        ex.spin_until_future_complete(future, timeout_sec=max(0.0, timeout_s))
        self._want = None
        return future.result() if future.done() else None

    def nonce(self, ex, timeout_s: float) -> str:
        """The driver instance's nonce: its latest report's, else the next one's ('' if none came)."""
        if self.reports and self.reports[-1].get("control_nonce"):
            return self.reports[-1]["control_nonce"]
        report = self.wait(ex, lambda r: bool(r.get("control_nonce")), timeout_s)
        return report["control_nonce"] if report else ""


def _spin_for(ex, node, seconds: float, until=None) -> None:
    """Spin for up to `seconds` [steady], or until until() holds (looked at every CHECK_S)."""
    from rclpy.clock import Clock, ClockType
    from rclpy.task import Future

    future = Future()

    def check() -> None:
        if until is not None and until() and not future.done():
            future.set_result(True)

    timer = node.create_timer(CHECK_S, check, clock=Clock(clock_type=ClockType.STEADY_TIME))
    check()
    if not future.done():
        ex.spin_until_future_complete(future, timeout_sec=seconds)
    node.destroy_timer(timer)


def _estop(args, node, ex, driver: _Driver) -> int:
    """Publish fes/estop (true: stop, false: release) every ESTOP_REPEAT_S until the driver's own
    report acknowledges it (stop: latched with the input asserted; release: input released)."""
    from fes_msgs_py import convert
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import qos_for

    asserted = UNSIGNED[args.operation]
    want = "true" if asserted else "false"

    def acked(r: dict[str, str]) -> bool:
        return r.get("estop_input") == want and (not asserted or r.get("estop_latched") == "true")

    pub = node.create_publisher(convert.Bool, T.ESTOP, qos_for(T.ESTOP))
    t0 = time.monotonic()
    sends = 0
    while time.monotonic() - t0 < args.timeout:
        pub.publish(convert.estop_msg(asserted))
        sends += 1
        if driver.wait(ex, acked, min(ESTOP_REPEAT_S, args.timeout - (time.monotonic() - t0))) is not None:
            print(f"{PROG}: {args.operation} acknowledged by {driver.status_name.split(':')[0]} after "
                  f"{time.monotonic() - t0:.2f} s ({sends} sent on {T.ESTOP})")
            return 0
    print(f"{PROG}: error: {args.operation}: no acknowledgement from {driver.status_name.split(':')[0]} on "
          f"domain {args.domain_id} within {args.timeout:g} s ({sends} sent on {T.ESTOP}; the last stays "
          f"latched on the topic for a driver that joins)", file=sys.stderr)
    return EXIT_NOT_ACKNOWLEDGED


def _signed(args, signer, node, ex, driver: _Driver) -> int:
    """Sign the operation for the driver instance's nonce, send it and wait for the driver's own
    answer to its sequence; signed anew and sent again (a fresh sequence) after ANSWER_WAIT_S
    without one, until --timeout."""
    from fes_msgs_py import auth, convert
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import qos_for

    op = SIGNED[args.operation]
    name = driver.status_name.split(":")[0]
    pub = node.create_publisher(convert.String, T.STIM_CONTROL, qos_for(T.STIM_CONTROL))
    deadline = time.monotonic() + args.timeout
    attempts = 0
    while time.monotonic() < deadline:
        nonce = driver.nonce(ex, deadline - time.monotonic())
        if not nonce:
            break
        _spin_for(ex, node, deadline - time.monotonic(), lambda: pub.get_subscription_count() > 0)
        text = auth.control_text(signer, op, nonce, time.time_ns())
        parsed = auth.parse_tag(auth.parse_control(text)[2])
        assert parsed is not None
        ref = f"{op} #{parsed[0]}:"
        pub.publish(convert.control_msg(text))
        attempts += 1
        answer = driver.wait(ex, lambda r: r.get("last_control", "").startswith(ref),
                             min(ANSWER_WAIT_S, deadline - time.monotonic()))
        if answer is not None:
            print(f"{PROG}: {name}: {answer['last_control']}")
            return 0 if ": done:" in answer["last_control"] else 1
    what = (f"no answer from {name} ({attempts} attempts)" if attempts
            else f"no stimulator driver {name!r} (no /diagnostics of it)")
    print(f"{PROG}: error: {op}: {what} on domain {args.domain_id} within {args.timeout:g} s", file=sys.stderr)
    return 1


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.context import Context

    from fes_graph.spin import make_executor

    from fes_msgs_py import auth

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
        driver = _Driver(node, args.driver_node)
        if signer is None:
            return _estop(args, node, ex, driver)
        return _signed(args, signer, node, ex, driver)
    finally:
        ctx.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
