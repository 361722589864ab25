"""The live view, proven without a screen: a WebSocket client speaking the Foxglove protocol
subscribes to ``fes-launch --foxglove`` and to ``fes-replay --foxglove`` and decodes the CDR it
receives (``rclpy.serialization.deserialize_message``) into joint states and markers.

Protocol (foxglove-sdk 0.30, subprotocol ``foxglove.sdk.v1``): the server sends JSON
``serverInfo`` and ``advertise`` (channels: id, topic, encoding, schemaName, schemaEncoding,
schema); the client sends ``subscribe`` with its own subscription ids; the server then sends
binary frames: opcode 0x01, uint32 subscription id, uint64 log time [ns], payload (LE).
Servers listen on port 0 (a free port, read from the process's output); the processes are
stopped by the ``ros_domain`` / ``launch`` fixtures, also on failure.
"""
from __future__ import annotations

import json
import re
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from fes_launch.processes import script_argv
from fes_msgs_py import convert as c
from fes_msgs_py.topics import GRAPH_TOPICS, msg_type

GRAPH_BAG = Path(__file__).parent / "data" / "graph_pdmr_lockstep_100hz_1p5s.mcap"
SUBPROTOCOL = "foxglove.sdk.v1"
_FRAME = struct.Struct("<BIQ")            # opcode, subscription id, log time [ns]
WANTED = ("/joint_states", "/plant/stick_figure")


def _port(proc, pattern: str, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = re.search(pattern, proc.output())
        if m:
            return int(m.group(1))
        assert proc.running(), proc.output()[-3000:]
        time.sleep(0.05)
    pytest.fail(f"no port printed within {timeout_s} s:\n{proc.output()[-3000:]}")


def _receive(port: int, n_each: int, timeout_s: float) -> tuple[dict, dict[str, list[tuple[int, object]]]]:
    """Connect, subscribe to WANTED as they are advertised, collect n_each messages of each
    (log time, decoded message).  Returns (advertised channels by topic, messages by topic)."""
    deadline = time.monotonic() + timeout_s
    while True:                                   # the server may still be starting
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5,
                         proxy=None)
            break
        except (OSError, InvalidStatus):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    channels: dict[str, dict] = {}
    sub_topic: dict[int, str] = {}
    got: dict[str, list[tuple[int, object]]] = {t: [] for t in WANTED}
    info = None
    with ws:
        while any(len(v) < n_each for v in got.values()):
            left = deadline - time.monotonic()
            assert left > 0, f"timed out: advertised {sorted(channels)}, got { {t: len(v) for t, v in got.items()} }"
            try:
                frame = ws.recv(timeout=left)
            except TimeoutError:
                continue
            except ConnectionClosed:
                pytest.fail(f"the server closed first: advertised {sorted(channels)}, "
                            f"got { {t: len(v) for t, v in got.items()} }")
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "serverInfo":
                    info = op
                elif op["op"] == "advertise":
                    new = []
                    for ch in op["channels"]:
                        channels[ch["topic"]] = ch
                        if ch["topic"] in WANTED and ch["topic"] not in sub_topic.values():
                            sid = len(sub_topic) + 1
                            sub_topic[sid] = ch["topic"]
                            new.append({"id": sid, "channelId": ch["id"]})
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                elif op["op"] == "status":
                    # foxglove-sdk 0.30 can advertise a channel a moment before it accepts
                    # subscriptions to it ("Unknown channel ID: N"): ask again
                    m = re.fullmatch(r"Unknown channel ID: (\d+)", op["message"])
                    assert m, op
                    cid = int(m.group(1))
                    sid = next(i for i, t in sub_topic.items() if channels[t]["id"] == cid)
                    time.sleep(0.05)
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": cid}]}))
                continue
            opcode, sid, log_ns = _FRAME.unpack_from(frame)
            assert opcode == 0x01 and sid in sub_topic, (opcode, sid)
            topic = sub_topic[sid]
            got[topic].append((log_ns, deserialize_message(frame[_FRAME.size:], msg_type(topic.lstrip("/")))))
    assert info is not None and info["name"] == "fes"
    for t in WANTED:                               # ROS 2 schemas, the raw CDR
        ch = channels[t]
        assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
        assert ch["schemaName"] == GRAPH_TOPICS[t.lstrip("/")]
        assert ch["schema"].startswith("#") or "MSG: " in ch["schema"]   # the full .msg text
    return channels, {t: v[:n_each] for t, v in got.items()}


def test_launch_foxglove_serves_joint_states_and_markers(launch, tmp_path):
    run_dir = tmp_path / "run"
    # 6 s of realtime, 6 s of wall time: /diagnostics (each node once per second of wall time) must
    # reach 20 before the run ends and the server with it (lockstep under --rt auto runs at
    # 3.4-5.4x real time: the run and the server ended before a joint_states reached the client)
    proc = launch("--mode", "realtime", "--strategy", "none", "--duration", "6", "--foxglove", "0", "--hang-timeout", "10",
                  "--log-dir", str(run_dir))
    assert re.search(r"started foxglove \(pid \d+\)", proc.output()) or proc.running()
    log = run_dir / "foxglove.log"
    deadline = time.monotonic() + 30.0
    while not (log.exists() and "serving" in log.read_text()):
        assert proc.running() and time.monotonic() < deadline, proc.output()[-3000:]
        time.sleep(0.05)
    port = int(re.search(r"serving \d+ topics on ws://127\.0\.0\.1:(\d+)", log.read_text()).group(1))
    channels, got = _receive(port, 20, 45.0)
    assert {"/joint_states", "/plant/stick_figure", "/diagnostics"} <= set(channels)
    # strategy none, seated, lifted by the arms at most part of the way: every pose the client got lies
    # in the envelope of the same 6 s run in process, widened by 0.1 rad (a realtime run with deadline
    # misses is not the same run; the client's 20 samples may come from any part of it on a busy machine)
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run
    angles = run(make_strategy("none", rate_hz=100.0), RunConfig(6.0, 100.0)).series(lambda o: o.joint_angle_rad)
    lo, hi = angles.min(axis=0) - 0.1, angles.max(axis=0) + 0.1
    for _, msg in got["/joint_states"]:
        js = c.joint_state_from_msg(msg)                       # the contract's own checks
        assert np.all((lo < js.angles_rad) & (js.angles_rad < hi)), (js, lo, hi)
    for _, msg in got["/plant/stick_figure"]:
        assert len(msg.markers) == 5 and {m.header.frame_id for m in msg.markers} == {"ground"}
        body, _ = c.stick_figure_from_msg(msg)
        assert body[0].tolist() == pytest.approx([0.0, 0.0, 0.08])    # the ankle, 8 cm above the floor
        assert body[2, 2] > 0.4 and body[3, 2] > body[2, 2]           # hip above the seat level, shoulder above
    assert proc.wait(60.0) == 0, proc.output()[-3000:]


def test_replay_foxglove_serves_the_bag(ros_domain):
    from bags.reader import open_bag
    reader = open_bag(GRAPH_BAG)
    recorded = [c.joint_state_from_msg(m).angles_rad for _, m in reader.decoded(["/joint_states"])]
    n_markers = {len(m.markers) for _, m in reader.decoded(["/plant/stick_figure"])}
    play = ros_domain.start(script_argv("fes-replay", "bags.replay", str(GRAPH_BAG), "--foxglove", "0",
                                        "--loop", "-q"), name="replay")
    port = _port(play, r"serving Foxglove on ws://127\.0\.0\.1:(\d+)", 30.0)
    _, got = _receive(port, 30, 45.0)
    bag = {tuple(a) for a in recorded}
    for _, msg in got["/joint_states"]:                     # exactly what the bag holds
        assert tuple(c.joint_state_from_msg(msg).angles_rad) in bag
    assert {len(m.markers) for _, m in got["/plant/stick_figure"]} <= n_markers
    times = [t for t, _ in got["/joint_states"]]
    assert all(0 <= t <= reader.end_ns for t in times)      # the recorded log times


def test_port_in_use_is_one_clear_error():
    from bags.live import FoxgloveSink
    first = FoxgloveSink(port=0)
    try:
        with pytest.raises(RuntimeError, match=rf"cannot serve on 127\.0\.0\.1:{first.port}: .*in use"):
            FoxgloveSink(port=first.port)
    finally:
        first.close()
