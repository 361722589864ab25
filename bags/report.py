"""``fes-report BAG --out DIR [--animation OUT.gif]``: metrics, figure and animation of a run recorded from the node graph.

Reads the contract topics (``fes_msgs_py.topics``) from an MCAP bag, decodes them with
``fes_msgs_py.convert``, aligns them per tick by header stamp, builds the same
:class:`fes_sim.metrics.RunArrays` the in-process runner gives, and writes

* ``DIR/metrics.json``: ``{"metrics": compute_metrics(...), "source": {...}, "run_config": {...}}``
  (``source`` says which bag, topics, ticks and reference were used);
* ``DIR/run.png``: :func:`fes_sim.plots.plot_run`;
* with ``--animation OUT.gif``: the stick figure over time (:func:`fes_sim.animation.write_animation`,
  the geometry of the ``plant/stick_figure`` markers, REP 103 seen from the patient's right, the
  seat placed under the first tick's hip), ``--fps`` frames per second of the run (default 20);
  ``--out`` may then be left out;

and prints the human summary (``fes_sim.metrics.summary_text``).

Ticks: the header stamps of ``joint_states`` (the plant's output at t_k).  A tick counts when
every *required* topic has a message with that stamp: ``joint_states``, ``shoulder_state``,
``handle_wrench``, ``plant/seat_reaction``, ``plant/ground_reaction``.  ``stimulation/applied``
and ``stimulation/command`` are optional (pulse-width panel; nan where a tick lacks them).
Ticks lacking a required topic are dropped and counted (stderr).  The plant publishes every
tick, also the ones a realtime plant catches up after a late timer callback, so in a bag of
``fes-launch --record`` the ticks are evenly spaced; a gap ("uneven tick interval") means
lost messages, and the metrics then use the first interval as the tick length.  Times [s] are
the stamps since the run's start: 0 in a lockstep run's bag (``run_config`` ``mode`` lockstep:
the stamps are sim time, 0 at the seated start), else the start the plant's signed tags announce
(a realtime run's stamps are ROS time, the wall clock, and the plant restamps each copy of tick 0
it republishes: the copies before the answered one are left out, ``source["restamped_copies"]``),
else the earliest ``joint_states`` stamp (``fes-launch --record`` records from tick 0 on);
``source`` gives it as ``stamp_origin_ns``.

Patient: the bag's run configuration ``patient`` (the whole parameter set, recorded by
``fes-launch``); a bag without one is reported for the paper's patient, with a warning.
Derived values: hip height and the stick figures from the joint angles and the patient's
segment lengths (as the plant computes them); COP x = torque.z / force.y of
``plant/ground_reaction`` and the (A14) check against the patient's foot, false when
force.y <= 0 (as the plant does); half body weight and upright hip height from its segments.  The wall time of the run is not in the bag, so
``realtime_factor`` is None.

Reference for the tracking metric, first that applies: ``--reference-csv FILE``; the bag's
``run_config`` entry ``reference_csv`` (a path, relative to the bag's directory if not
absolute); the ``run_config`` entry ``seated_pose`` (the pose fes-launch gave the arm model);
else ``fes_sim.runner.default_reference`` (minimum-jerk, from the seated pose to
upright standing of the default segments) started at the first tick's hip position and trunk
inclination, as the runner and the graph's arm model do.  The pose is the earliest
``joint_states`` message (even when that tick lacks other topics, e.g. a recorder that
subscribed late), so this reproduces their reference whenever the bag has the plant's t = 0
state and the run used the default segment parameters (a warning says when it has not).

Strategy name: ``--strategy``, else ``run_config`` ``strategy``, else "unknown".

Topics are found by name: ``/joint_states``, ``joint_states`` or ``/<ns>/joint_states``;
``--namespace NS`` picks one namespace when the bag holds several.

Errors (one ``fes-report: error:`` line, exit 2): missing, empty, non-MCAP or corrupt file;
a truncated bag (recorder killed) unless ``--allow-truncated`` (then the readable prefix is
reported, with a warning); a required topic missing or of the wrong type; a message that
does not decode or violates the contract; fewer than 2 complete ticks.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .reader import BagError, BagReader, open_bag

#: Contract topics the metrics need, and the optional ones the figure uses.
REQUIRED_TOPICS = ("joint_states", "shoulder_state", "handle_wrench", "plant/seat_reaction",
                   "plant/ground_reaction")
OPTIONAL_TOPICS = ("stimulation/applied", "stimulation/command")


class ReportError(Exception):
    """The bag cannot be reported on; the message says why (one line)."""


@dataclass
class BagRun:
    """What :func:`arrays_from_bag` found: the arrays and how they were built."""

    arrays: object                     # fes_sim.metrics.RunArrays
    source: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    plant_params: object = None        # fes_plant_node.params.PlantParams of the run


def resolve_topics(reader: BagReader, namespace: str | None = None) -> dict[str, str]:
    """Contract name -> the bag's topic name, for the required and optional topics present.

    Raises ReportError for a missing required topic, an ambiguous name (several namespaces:
    give ``namespace``) or a topic of the wrong type.
    """
    from fes_msgs_py.topics import GRAPH_TOPICS
    in_bag = reader.topics
    found: dict[str, str] = {}
    for name in REQUIRED_TOPICS + OPTIONAL_TOPICS:
        if namespace is not None:
            ns = "/" + namespace.strip("/")
            candidates = [t for t in in_bag if t == f"{ns}/{name}" or (ns == "/" and t == name)]
        else:
            candidates = [t for t in in_bag if t in (name, "/" + name) or t.endswith("/" + name)]
        if len(candidates) > 1:
            raise ReportError(f"topic {name!r} is in the bag {len(candidates)} times "
                              f"({', '.join(sorted(candidates))}); choose one with --namespace")
        if not candidates:
            if name in REQUIRED_TOPICS:
                where = f" under namespace {namespace!r}" if namespace is not None else ""
                raise ReportError(f"required topic {name!r} is not in the bag{where} (it has: "
                                  f"{', '.join(sorted(in_bag)) or 'no topics'})")
            continue
        topic = candidates[0]
        want = GRAPH_TOPICS[name]
        if in_bag[topic].type != want:
            raise ReportError(f"topic {topic!r} has type {in_bag[topic].type!r}, the contract "
                              f"says {want!r}")
        found[name] = topic
    return found


def _decode_all(reader: BagReader, topics: dict[str, str]) -> dict[str, dict[int, object]]:
    """Contract name -> {stamp_ns: decoded value}.  A repeated stamp keeps the first message: the
    one a lockstep plant took for its tick; the driver's controlled stop after the last tick
    publishes its ramp at that tick's stamp (sim time stands still once the plant stopped)."""
    from fes_msgs_py import convert as c
    decoders = {
        "joint_states": lambda m: (lambda s: (s.stamp_ns, s))(c.joint_state_from_msg(m)),
        "shoulder_state": lambda m: (lambda sv: (sv[1], sv[0]))(c.shoulder_state_from_msg(m)),
        "handle_wrench": lambda m: (lambda lv: (lv[1], lv[0]))(c.shoulder_load_from_msg(m)),
        "plant/seat_reaction": lambda m: (lambda r: (r.stamp_ns, r))(c.reaction_from_msg(m)),
        "plant/ground_reaction": lambda m: (lambda r: (r.stamp_ns, r))(c.reaction_from_msg(m)),
        "stimulation/applied": lambda m: (lambda s: (s.stamp_ns, s))(c.stim_command_from_msg(m)),
        "stimulation/command": lambda m: (lambda s: (s.stamp_ns, s))(c.stim_command_from_msg(m)),
    }
    by_topic = {v: k for k, v in topics.items()}
    out: dict[str, dict[int, object]] = {name: {} for name in topics}
    counts = {name: 0 for name in topics}
    try:
        for bm, msg in reader.decoded(list(topics.values())):
            name = by_topic[bm.topic]
            counts[name] += 1
            try:
                stamp, value = decoders[name](msg)
            except ValueError as exc:
                raise ReportError(f"message {counts[name]} on {bm.topic!r} (log time "
                                  f"{bm.log_time_ns} ns) violates the contract: {exc}") from None
            out[name].setdefault(stamp, value)
    except BagError as exc:
        raise ReportError(str(exc)) from None
    except ReportError:
        raise
    except Exception as exc:   # deserialisation of corrupt CDR raises various types
        raise ReportError(f"cannot decode the bag's messages: {type(exc).__name__}: {exc}") from None
    return out


def _run_origin(joint_states: dict, stamps: list[int], lockstep: bool) -> tuple[int, int]:
    """(the run's start [ns], how many of the sorted stamps precede it).  The start is the newest
    the plant's signed tags announce (``convert.JointSample.run_start_ns``: a realtime plant
    restamps each copy of tick 0 it republishes, and the copies before the one answered are
    superseded, not ticks); without an announced start 0 in lockstep, else the earliest stamp."""
    announced = [j.run_start_ns for j in joint_states.values() if j.run_start_ns is not None]
    origin = max(announced) if announced else (0 if lockstep or not stamps else stamps[0])
    return origin, sum(1 for s in stamps if s < origin)


def _load_reference(path: str | os.PathLike):
    from arm_model_node.reference import load_reference_csv
    try:
        return load_reference_csv(path)
    except OSError as exc:
        raise ReportError(f"reference CSV {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ReportError(str(exc)) from None


def _reference_from_first_pose(phi0, plant_params):
    """The default reference (``arm_model_node.core.reference_from_seated_pose``, as the runner's)
    from the seated pose of the bag's first tick and the patient's segments."""
    from arm_model_node.core import reference_from_seated_pose
    from fes_msgs_py.seated import SeatedPose
    from fes_msgs_py.joints import segment_from_joint
    th1, th2, th3 = segment_from_joint(phi0).tolist()
    seg = plant_params.segments
    hip = (seg.length_m[0] * math.sin(th1) + seg.length_m[1] * math.sin(th2),
           seg.length_m[0] * math.cos(th1) + seg.length_m[1] * math.cos(th2))
    reference = reference_from_seated_pose(SeatedPose(hip[0], hip[1], th3, seg.shoulder_m,
                                                      seg.length_m[0] + seg.length_m[1] + seg.shoulder_m))
    return reference, {"kind": "min_jerk_from_initial_pose", "hip_m": list(hip), "trunk_rad": th3,
                       "from": "first tick, as fes_sim.runner.default_reference"}


def _patient_of(run_config: dict, warnings: list[str]):
    """(PlantParams, name) of the run: the bag's run configuration ``patient`` (the whole set,
    as fes-launch records it); without one, the paper's patient, with a warning."""
    from fes_plant_node.patients import PATIENTS, PatientError, params_from_dict
    rec = run_config.get("patient")
    if rec is None:
        warnings.append("the bag's run configuration has no patient: metrics use the paper's patient")
        return PATIENTS["paper"][1](), "paper (assumed: not in the bag)"
    try:
        rec = json.loads(rec) if isinstance(rec, str) else rec
        return params_from_dict(rec["params"], where="run_config patient"), rec["name"]
    except (ValueError, KeyError, TypeError, PatientError) as exc:
        raise ReportError(f"run_config patient: {' '.join(str(exc).split())}") from None


def arrays_from_bag(reader: BagReader, namespace: str | None = None,
                    reference_csv: str | os.PathLike | None = None, plant_params=None,
                    arm_params=None) -> BagRun:
    """RunArrays of a recorded run (see the module docstring for every rule)."""
    from arm_model_node.arm import ArmParams
    from fes_msgs_py.channels import CHANNELS
    from fes_msgs_py.joints import segment_from_joint
    from fes_plant_node.com import body_com_m
    from fes_sim.metrics import RunArrays

    warnings: list[str] = []
    patient = "given"
    if plant_params is None:
        plant_params, patient = _patient_of(reader.run_config(), warnings)
    p = plant_params
    a = arm_params or ArmParams()
    topics = resolve_topics(reader, namespace)
    data = _decode_all(reader, topics)

    rc = reader.run_config()
    stamps = sorted(data["joint_states"])
    origin, copies = _run_origin(data["joint_states"], stamps, rc.get("mode") == "lockstep")
    stamps = stamps[copies:]
    ticks = [s for s in stamps if all(s in data[n] for n in REQUIRED_TOPICS)]
    dropped = len(stamps) - len(ticks)
    if dropped:
        missing = {n: sum(1 for s in stamps if s not in data[n]) for n in REQUIRED_TOPICS[1:]}
        warnings.append(f"{dropped} of {len(stamps)} joint_states ticks lack a required topic "
                        f"and were dropped ({', '.join(f'{n}: {k}' for n, k in missing.items() if k)})")
    if len(ticks) < 2:
        raise ReportError(f"only {len(ticks)} complete tick(s) in the bag (joint_states stamps "
                          f"{len(stamps)}); need at least 2")
    steps = np.diff(np.array(ticks, dtype=np.int64))
    step_ns = int(np.median(steps))
    gaps = int(np.sum(steps != step_ns))
    if gaps:
        warnings.append(f"{gaps} uneven tick interval(s) (median {step_ns / 1e6:g} ms); metrics "
                        f"use the first interval as the tick length")
    if ticks[0] != origin:
        warnings.append(f"the first complete tick is at t = {(ticks[0] - origin) / 1e9:g} s, not 0: the "
                        f"metrics miss the start of the run")

    t_s = (np.array(ticks, dtype=np.int64) - origin) * 1e-9
    js = [data["joint_states"][s] for s in ticks]
    sh = [data["shoulder_state"][s] for s in ticks]
    ld = [data["handle_wrench"][s] for s in ticks]
    seat = [data["plant/seat_reaction"][s] for s in ticks]
    gr = [data["plant/ground_reaction"][s] for s in ticks]
    chain = (p.segments.length_m[0], p.segments.length_m[1], p.segments.shoulder_m)
    phi = np.array([j.angles_rad for j in js])

    ref_source: dict
    if reference_csv is None and isinstance(rc.get("reference_csv"), str) and rc["reference_csv"]:
        ref_path = Path(rc["reference_csv"])
        if not ref_path.is_absolute():
            ref_path = Path(reader.path).parent / ref_path
        reference_csv = ref_path
        ref_source = {"kind": "csv", "path": str(ref_path), "from": "run_config reference_csv"}
    elif reference_csv is not None:
        ref_source = {"kind": "csv", "path": str(reference_csv), "from": "--reference-csv"}
    if reference_csv is not None:
        reference = _load_reference(reference_csv)
    elif isinstance(rc.get("seated_pose"), dict):     # the pose the arm reference was given
        from arm_model_node.core import reference_from_seated_pose
        from fes_msgs_py.seated import SeatedPose
        reference = reference_from_seated_pose(SeatedPose(**rc["seated_pose"]))
        ref_source = {"kind": "min_jerk_from_initial_pose", "from": "run_config seated_pose", **rc["seated_pose"]}
    else:
        first = data["joint_states"][stamps[0]]     # the earliest pose, even if its tick is incomplete
        reference, ref_source = _reference_from_first_pose(first.angles_rad, p)
        ref_source["pose_stamp_s"] = (stamps[0] - origin) / 1e9
        if stamps[0] != origin:
            warnings.append(f"the first joint_states is at t = {(stamps[0] - origin) / 1e9:g} s, not 0: the "
                            f"reference is rebuilt from that pose, not the seated start")
    desired = [reference.desired(float(t)) for t in t_s]

    def stim(name):
        if name not in data:
            return None
        rows = np.full((len(ticks), len(CHANNELS)), np.nan)
        freq = np.full((len(ticks), len(CHANNELS)), np.nan)
        for k, s in enumerate(ticks):     # decoding checked the channels are CHANNELS
            cmd = data[name].get(s)
            if cmd is not None:
                rows[k], freq[k] = cmd.pulse_width_us, cmd.frequency_hz
        absent = int(np.sum(np.isnan(rows[:, 0])))
        if absent:
            warnings.append(f"{name}: {absent} of {len(ticks)} ticks have no message")
        return rows, freq

    applied = stim("stimulation/applied")
    command = stim("stimulation/command")
    gy = np.array([g.force_y_n for g in gr])
    cop = np.array([g.cop_x_m for g in gr])
    with np.errstate(invalid="ignore"):
        cop_ok = (gy > 0.0) & (cop >= -p.foot.heel_m) & (cop <= p.foot.toes_m)
    cop = np.where(gy > 0.0, cop, np.nan)
    partial = RunArrays(
        t_s=t_s, joint_angle_rad=phi, hip_y_m=np.zeros(len(ticks)),
        upright_hip_y_m=p.segments.length_m[0] + p.segments.length_m[1],
        seat_force_y_n=np.array([r.force_y_n for r in seat]), ground_force_y_n=gy,
        shoulder_force_y_n=np.array([x.force_y_n for x in ld]),
        shoulder_xy_m=np.array([[s.x_m, s.y_m] for s in sh]),
        desired_xy_m=np.array([[d.x_m, d.y_m] for d in desired]),
        cop_ok=cop_ok, half_body_weight_n=sum(p.segments.mass_kg) * p.segments.gravity_m_s2,
        wall_s=0.0, chain_m=chain,
        trunk_rad=np.array([s.trunk_rad for s in sh]),
        desired_trunk_rad=np.array([d.trunk_rad for d in desired]),
        shoulder_force_x_n=np.array([x.force_x_n for x in ld]),
        shoulder_moment_nm=np.array([x.moment_nm for x in ld]),
        seat_force_x_n=np.array([r.force_x_n for r in seat]),
        ground_force_x_n=np.array([g.force_x_n for g in gr]),
        cop_x_m=cop, foot_m=(p.foot.heel_m, p.foot.toes_m),
        applied_pulse_width_us=None if applied is None else applied[0],
        applied_frequency_hz=None if applied is None else applied[1],
        commanded_pulse_width_us=None if command is None else command[0],
        arm_limits=(a.force_x_limit_n, a.force_y_limit_n, a.moment_limit_nm),
        com_x_m=body_com_m(segment_from_joint(phi), p.segments)[:, 0])
    from dataclasses import replace
    arrays = replace(partial, hip_y_m=partial.body_points_m()[:, 2, 1])
    source = {
        "bag": os.path.abspath(reader.path), "complete": reader.complete,
        "problem": reader.problem, "topics": topics, "ticks": len(ticks),
        "dropped_ticks": dropped, "restamped_copies": copies, "stamp_origin_ns": origin, "first_stamp_s": (ticks[0] - origin) / 1e9,
        "last_stamp_s": (ticks[-1] - origin) / 1e9, "tick_s": step_ns / 1e9, "reference": ref_source,
        "patient": patient,
    }
    return BagRun(arrays, source, warnings, plant_params=p)


# ----------------------------------------------------------------------------------- CLI


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):   # one line, exit 2 (argparse prints usage + error)
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fes-report", description=__doc__.split("\n\n")[0].replace("``", ""),
                epilog="Exit status: 0 ok, 2 unusable bag or bad arguments (one 'error:' line). "
                       "Warnings (dropped ticks, truncated bag with --allow-truncated) go to stderr.")
    p.add_argument("bag", help="MCAP file recorded from the node graph (or a rosbag2 directory "
                               "holding one)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory (created if missing): metrics.json and run.png (needed "
                        "unless --animation is given)")
    p.add_argument("--animation", metavar="OUT.gif",
                   help="also write the stick figure over time as an animated GIF")
    from fes_sim.animation import DEFAULT_FPS
    from fes_sim.argtypes import positive_float
    p.add_argument("--fps", type=positive_float, default=DEFAULT_FPS, metavar="N",
                   help=f"frames per second of the run in --animation (default {DEFAULT_FPS:g})")
    p.add_argument("--reference-csv", metavar="FILE",
                   help="reference trajectory for shoulder_tracking_rms_m (columns t_s, "
                        "shoulder_x_m, shoulder_y_m, trunk_inclination_rad); default: the bag's "
                        "run_config reference_csv, else the default minimum-jerk reference "
                        "from the first tick's pose")
    p.add_argument("--namespace", metavar="NS",
                   help="namespace of the graph's topics when the bag holds several")
    p.add_argument("--strategy", metavar="NAME",
                   help="strategy label in the metrics (default: run_config 'strategy', else "
                        "'unknown')")
    p.add_argument("--allow-truncated", action="store_true",
                   help="report the readable prefix of a truncated bag instead of failing")
    return p


def _write_json(path: Path, obj) -> None:
    from fes_sim.cli import json_safe
    path.write_text(json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = "fes-report"

    def fail(msg: str) -> int:
        print(f"{prog}: error: {' '.join(str(msg).split())}", file=sys.stderr)
        return 2

    if args.out is None and args.animation is None:
        return fail("nothing to write: give --out DIR and/or --animation OUT.gif (see --help)")
    out = None if args.out is None else Path(args.out)
    if out is not None and out.exists() and not out.is_dir():
        return fail(f"--out {out} exists and is not a directory")
    if args.animation is not None and Path(args.animation).suffix.lower() != ".gif":
        return fail(f"--animation {args.animation}: the file name must end in .gif")
    try:
        reader = open_bag(args.bag)
        if not reader.complete and not args.allow_truncated:
            return fail(f"{reader.path}: truncated or unclosed bag ({reader.problem}); "
                        f"{reader.readable_bytes} of {reader.size_bytes} bytes readable. "
                        f"Use --allow-truncated to report the readable part, or fes-bag-info")
        run = arrays_from_bag(reader, args.namespace, args.reference_csv)
    except (BagError, ReportError) as exc:
        return fail(str(exc))
    if not reader.complete:
        run.warnings.insert(0, f"truncated bag ({reader.problem}); reporting the readable "
                               f"{reader.readable_bytes} of {reader.size_bytes} bytes")
    for w in run.warnings:
        print(f"{prog}: warning: {w}", file=sys.stderr)

    from fes_sim.metrics import compute_metrics, summary_text
    from fes_sim.plots import plot_run
    rc = reader.run_config()
    strategy = args.strategy or (rc.get("strategy") if isinstance(rc.get("strategy"), str) else None) \
        or "unknown"
    metrics = compute_metrics(run.arrays, strategy)
    title = f"{strategy} (from {os.path.basename(reader.path)}, {run.source['ticks']} ticks)"
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            _write_json(out / "metrics.json", {"metrics": metrics, "source": run.source,
                                               "warnings": run.warnings, "run_config": rc})
            plot_run(run.arrays, out / "run.png", title=title)
        except OSError as exc:
            return fail(f"cannot write to {out}: {exc.strerror or exc}")
    print(summary_text(metrics))
    if out is not None:
        print(f"wrote {out / 'metrics.json'} and {out / 'run.png'}")
    if args.animation is not None:
        from fes_sim.animation import write_animation
        a = run.arrays
        try:
            n = write_animation(a.t_s, a.joint_angle_rad, run.plant_params.figure_dims(a.joint_angle_rad[0]),
                                args.animation, fps=args.fps, title=title)
        except OSError as exc:
            return fail(f"cannot write {args.animation}: {exc.strerror or exc}")
        print(f"wrote {args.animation} ({n} frames, {args.fps:g} fps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
