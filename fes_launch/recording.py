"""``fes-launch --record``: the recording handshake and the published-vs-recorded accounting.

Handshake (docs/GRAPH.md "Recording and replay"): the recorder subscribes (run record
``fes-record.recording``), then matches the publishers listed by :func:`ready_when_matched`
(``fes-record.ready``); every node's ``/diagnostics`` must say that each of its publishers has
matched the recorder (:func:`recording_connected`); only then does fes-launch open
``RECORDING_READY`` and the plant start tick 0.

Accounting (:func:`recording_summary`): the nodes' exit records (``published`` / ``early``
counts) against the recorder's exit record (``recorded``), per topic.
"""
from __future__ import annotations

from pathlib import Path

from fes_graph.counting import parse_subscriber_report
from fes_graph.run_records import exit_record_name, read_record
from fes_msgs_py import topics as T

RECORDER_NODE = "fes_recorder"       # fes-record's default --node-name
RECORDER_PROG = "fes-record"
RECORDING = f"{RECORDER_PROG}.recording"
READY = f"{RECORDER_PROG}.ready"

#: The topics each node publishes once per tick or per command (the stick figure at its viewer
#: rate; the recorder must match them all).
NODE_TOPICS: dict[str, tuple[str, ...]] = {
    "plant": (T.CLOCK, T.JOINT_STATES, T.SHOULDER_STATE, T.GROUND_REACTION, T.SEAT_REACTION, T.MUSCLES,
              T.STICK_FIGURE),
    "arm": (T.HANDLE_WRENCH,),
    "controller": (T.STIM_COMMAND,),
    "stimulator": (T.STIM_APPLIED,),
    "estimator": (T.JOINT_STATES, T.SHOULDER_STATE),
}
#: The plant's topics with ``--sensors imu``: its exact states on plant/true_*, and the IMUs.
PLANT_IMU_TOPICS: tuple[str, ...] = (T.CLOCK, T.TRUTH_JOINT_STATES, T.TRUTH_SHOULDER_STATE, T.GROUND_REACTION,
                                     T.SEAT_REACTION, T.MUSCLES, T.STICK_FIGURE, *T.IMU_TOPICS.values())


def ready_when_matched(nodes: list[str], sensors: str = "ideal") -> list[str]:
    """The recorder's ``--ready-when-matched`` list (TOPIC=N) for a graph of these nodes (sensors:
    fes-launch's ``--sensors``)."""
    want: dict[str, int] = {T.DIAGNOSTICS: len(nodes)}
    for key in nodes:
        topics = PLANT_IMU_TOPICS if key == "plant" and sensors == "imu" else NODE_TOPICS[key]
        want.update({t: 1 for t in topics})
    return [f"{t}={n}" for t, n in want.items()]


def recording_gaps(run_dir: Path, diagnostics: dict[str, dict], node_names: set[str]) -> list[str]:
    """What keeps the recording from being connected, one line each ([] once it is): the
    recorder's side (its ``ready`` record) and, per node and topic, a latest /diagnostics
    subscriber report without the recorder or with a subscriber not matched."""
    gaps = [] if read_record(run_dir, READY) is not None else [f"{RECORDER_PROG} has not matched every publisher"]
    for name in sorted(node_names):
        report = parse_subscriber_report(diagnostics.get(name, {}))
        if not report:
            gaps.append(f"{name}: no subscriber report yet")
        for topic, (matched, names) in sorted(report.items()):
            if RECORDER_NODE not in names or matched < len(names):
                gaps.append(f"{name} {topic}: {matched} matched of {len(names)}: {','.join(names) or '-'}")
    return gaps


def recording_connected(run_dir: Path, diagnostics: dict[str, dict], node_names: set[str]) -> bool:
    """Both sides matched: the recorder has every publisher (its ``ready`` record) and every
    node's latest /diagnostics says each of its publishers has matched the recorder."""
    return not recording_gaps(run_dir, diagnostics, node_names)


def recording_summary(run_dir: Path, progs: dict[str, str]) -> dict:
    """Published (the nodes' exit records; progs: node key -> program name) vs recorded (the
    recorder's exit record), per topic."""
    published: dict[str, int] = {}
    early: dict[str, int] = {}
    by_node: dict[str, dict] = {}
    for key, prog in progs.items():
        rec = read_record(run_dir, exit_record_name(prog))
        if rec is None:
            continue
        by_node[key] = {"published": rec["published"], "early": rec["early"]}
        for total, counts in ((published, rec["published"]), (early, rec["early"])):
            for t, n in counts.items():
                total[t] = total.get(t, 0) + int(n)
    recorder = read_record(run_dir, exit_record_name(RECORDER_PROG)) or {}
    recorded = {t: int(n) for t, n in recorder.get("recorded", {}).items()}
    # a node's first messages go out before its writer had matched the recorder ("early"):
    # they may or may not be in the bag; every other message must be
    lost = {t: n - early.get(t, 0) - recorded.get(t, 0) for t, n in published.items()}
    # of the early ones, those in the bag: what the topic's recording holds beyond the rest
    early_recorded = {t: max(0, min(e, recorded.get(t, 0) - (published[t] - e))) for t, e in early.items() if e}
    return {"published": published, "early": early, "recorded": recorded, "published_by_node": by_node,
            "early_recorded": early_recorded,
            "outside_graph": {t: n for t, n in recorded.items() if n and t not in published},
            "lost": {t: n for t, n in lost.items() if n > 0},
            "more_than_published": {t: recorded.get(t, 0) - n for t, n in published.items()
                                    if recorded.get(t, 0) > n},
            "nodes_without_counts": sorted(set(progs) - set(by_node)),
            "recorder_exit_record": bool(recorder)}
