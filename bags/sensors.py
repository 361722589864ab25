"""Estimated against true joint angles in a bag of a ``fes-launch --sensors imu`` run.

The estimator's ``joint_states`` and the plant's ``plant/true_joint_states`` are paired by header
stamp (the estimator answers every tick with the tick's stamp); per joint (ankle, knee, hip)
the RMS and the largest |estimate - truth| [deg] over the paired stamps.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bags.reader import open_bag
from fes_msgs_py import convert
from fes_msgs_py import topics as T
from fes_msgs_py.joints import JOINTS


def joint_estimate_error_deg(bag: str | Path) -> dict:
    """{"stamps": paired stamps, "estimated": joint_states stamps, "truth": truth stamps,
    "rms_deg": {joint: RMS}, "max_abs_deg": {joint: max}} of a bag with both topics."""
    reader = open_bag(bag)
    found: dict[str, dict[int, np.ndarray]] = {T.JOINT_STATES: {}, T.TRUTH_JOINT_STATES: {}}
    for m, msg in reader.decoded(["/" + t for t in found]):
        sample = convert.joint_state_from_msg(msg)
        found[m.topic.lstrip("/")].setdefault(sample.stamp_ns, sample.angles_rad)
    est, truth = found[T.JOINT_STATES], found[T.TRUTH_JOINT_STATES]
    stamps = sorted(set(est) & set(truth))
    if not stamps:
        raise ValueError(f"{bag}: no stamp has both {T.JOINT_STATES} and {T.TRUTH_JOINT_STATES}")
    err = np.degrees(np.array([est[s] - truth[s] for s in stamps]))
    return {"stamps": len(stamps), "estimated": len(est), "truth": len(truth),
            "rms_deg": {j: float(math.sqrt(np.mean(err[:, i] ** 2))) for i, j in enumerate(JOINTS)},
            "max_abs_deg": {j: float(np.abs(err[:, i]).max()) for i, j in enumerate(JOINTS)}}
