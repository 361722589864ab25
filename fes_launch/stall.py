"""fes-launch's stall watchdog for lockstep (issue 23, item 7): a graph whose plant stops ticking.

In lockstep the plant advances only when both inputs of its tick have come (``handle_wrench``
from the arm model, ``stimulation/applied`` from the driver, which applies the controller's
``stimulation/command``) and republishes an unanswered tick every ``republish_s`` (0.5 s).  A
tick that no republish gets answered is a stall: every node alive and reporting (so the hang
check, ``--hang-timeout``, sees nothing), no tick.  :class:`StallWatch` takes the plant's
``/diagnostics`` values (``ticks``, ``state``, ``stamp_ns``, ``waiting_for``:
``fes_plant_node.loop.PlantLoop.stats``) and says when no new tick came for ``timeout_s``, and
:func:`stalled_input` names the input the plant waits for and the node that did not answer.
"""
from __future__ import annotations

#: --stall-timeout's default [s, steady]: ten of the plant's republishes (0.5 s) of the waiting
#: tick went unanswered, and above the default --hang-timeout (3 s), so a node that hangs is
#: named as hung first; a lockstep tick normally takes milliseconds (docs/GRAPH.md).
STALL_TIMEOUT_S = 5.0


class StallWatch:
    """When did the plant's tick count last change [s, steady]?  Only while it is running; fes-launch
    asks from graph up on (every node reporting), so tick 0's start handshake counts from then."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._ticks: object = None
        self._since: float | None = None

    def stalled_s(self, plant: dict, now_s: float) -> float | None:
        """Seconds without a new tick if more than the timeout, else None.  plant: the plant's
        last /diagnostics values; now_s: steady time [s]."""
        if plant.get("state") != "running" or plant.get("ticks") != self._ticks or self._since is None:
            self._ticks, self._since = plant.get("ticks"), now_s
            return None
        silent = now_s - self._since
        return silent if silent > self.timeout_s else None

    def restart(self, now_s: float) -> None:
        """The clock starts again (fes-launch itself was not scheduled: not the graph's stall)."""
        if self._since is not None:
            self._since = now_s


def _stamp_s(value: object) -> str:
    try:
        return f"{int(str(value)) / 1e9:.3f} s"
    except ValueError:
        return "none yet"


def stalled_input(plant: dict, diag: dict[str, dict], running: set[str]) -> str:
    """The input the stalled plant waits for and who did not answer, in one line.

    plant: the plant's /diagnostics values; diag: every node's (by ROS node name); running: the
    ROS node names in the graph.  ``stimulation/applied`` missing: the controller named if its
    last answer is older than the plant's tick (or it is not in the graph), else the driver."""
    stamp = int(str(plant.get("stamp_ns", "0")))
    waiting = [w.strip() for w in str(plant.get("waiting_for", "-")).split(",") if w.strip() not in ("", "-")]
    parts = []
    for topic in waiting:
        if topic == "handle_wrench":
            if "arm_model" not in running:
                parts.append("handle_wrench: no arm_model in the graph")
            else:
                last = diag.get("arm_model", {}).get("last_stamp_ns", "-")
                parts.append(f"handle_wrench from arm_model (its last answer: {_stamp_s(last)})")
        elif topic == "stimulation/applied":
            ctl = diag.get("controller", {}).get("last_answered_stamp_ns", "-")
            if "controller" not in running:
                parts.append("stimulation/applied: no controller in the graph to command the stimulator_driver")
            elif str(ctl) == "-" or int(str(ctl)) < stamp:
                parts.append(f"stimulation/command from controller (its last answer: {_stamp_s(ctl)})")
            elif int(str(ctl)) > stamp:
                parts.append(f"stimulation/command from controller: it answered {_stamp_s(ctl)}, ahead of the "
                             f"plant's tick")
            else:
                parts.append("stimulation/applied from stimulator_driver (the controller answered the tick)")
    what = "; ".join(parts) if parts else "the plant has both inputs of the tick but did not advance"
    return f"the plant waits at tick {plant.get('ticks', '?')} (t = {stamp / 1e9:.3f} s) for {what}"
