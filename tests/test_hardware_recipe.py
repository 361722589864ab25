"""The swap recipe of docs/HARDWARE.md, run as written: the graph without plant and arm model, a
fake sensor driver publishing best-effort with wall-clock stamps, the controller answering.

The shell commands are the fenced block after ``<!-- swap-recipe -->``, run by ``bash -euo
pipefail`` in a temporary directory with nothing substituted: the environment holds this
test's ``ROS_DOMAIN_ID`` (the ``ros_domain`` fixture: localhost discovery), which the recipe
takes instead of its default.  The shell leads its own process group (the fixture stops it by
its pgid at teardown, also on failure), and the nodes fes-launch started (it prints their pids)
are killed by pid if any survived.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fes_launch.launch import launched_children
from fes_launch.processes import pid_alive

DOC = Path(__file__).resolve().parent.parent / "docs" / "HARDWARE.md"
MARK = "<!-- swap-recipe -->"


def recipe_commands() -> str:
    """The shell block right after the marker in docs/HARDWARE.md."""
    text = DOC.read_text()
    found = re.search(re.escape(MARK) + r"\n```bash\n(.*?)\n```", text, re.S)
    assert found, f"no ```bash block after {MARK} in {DOC}"
    return found.group(1)


def test_the_swap_recipe_runs_as_written(ros_domain, tmp_path):
    from bags.reader import open_bag
    from fes_msgs_py import convert as c

    commands = recipe_commands()
    assert "fes-launch --without plant --without arm" in commands and "fes-fake-sensors" in commands
    bag = tmp_path / "hardware.mcap"
    wall0 = time.time_ns()
    shell = ros_domain.start(["bash", "-euo", "pipefail", "-c", f"cd {tmp_path}\n{commands}"], name="recipe",
                             extra_env={"PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"})
    try:
        try:
            code = shell.wait(120.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the recipe did not finish within 120 s:\n{shell.output()[-4000:]}")
        wall1 = time.time_ns()
        out = shell.output()
        assert code == 0, out[-4000:]
        assert "graph up" in out and "wall seconds elapsed (no plant)" in out, out[-4000:]
        assert "stimulation/command" in out                        # fes-bag-info listed the answers
        reader = open_bag(bag)
        msgs: dict[str, list] = {}
        for m, msg in reader.decoded():
            msgs.setdefault(m.topic, []).append((m, msg))
        joints = [c.joint_state_from_msg(msg) for _, msg in msgs["/joint_states"]]
        cmds = [c.stim_command_from_msg(msg) for _, msg in msgs["/stimulation/command"]]
        loads = {c.shoulder_load_from_msg(msg)[1] for _, msg in msgs["/handle_wrench"]}
        pw = np.array([cmd.pulse_width_us for cmd in cmds])
        print(f"\nswap recipe: {len(joints)} joint_states recorded, {len(cmds)} commands from chrelms, "
              f"pulse width max {pw.max():.0f} us, on in {int(np.count_nonzero(pw.max(axis=1) > 0))} commands")
        # the controller answered the driver's samples, each with its stamp (CHRELMS: a pair); from
        # the first sample the recorder holds: the driver publishes before the graph is up, and the
        # recorder may match it after the controller does (CI: 80 commands of the first 0.8 s
        # answered samples published before the recorder's reader matched)
        assert len(cmds) >= 100, len(cmds)
        recorded_from = max(min(j.stamp_ns for j in joints), min(loads))
        answered = {cmd.stamp_ns for cmd in cmds if cmd.stamp_ns >= recorded_from}
        print(f"swap recipe: {len(cmds) - len(answered)} commands answered samples before the recording's first")
        assert len(answered) >= 100 and answered <= {j.stamp_ns for j in joints} & loads
        assert np.count_nonzero(pw.max(axis=1) > 0) >= 20 and pw.max() >= 50.0      # it stimulates the rise
        # every stamp and log time is ROS time (wall clock) within the run
        times = [t for items in msgs.values() for m, _ in items for t in (m.log_time_ns, m.publish_time_ns)]
        assert times and all(wall0 - 1e9 <= t <= wall1 + 1e9 for t in times)
    finally:
        for pid in launched_children(shell.output()).values():
            if pid_alive(pid):
                os.killpg(pid, signal.SIGKILL)
