"""docs/foxglove/fes_layout.json: valid JSON, its panels all placed, every topic it names a graph
topic, every plotted message path a field of that topic's type (and the array index the name
of its label: joint or channel)."""
from __future__ import annotations

import json
import re
from pathlib import Path

from fes_msgs_py.channels import CHANNELS
from fes_msgs_py.joints import JOINTS
from fes_msgs_py.topics import GRAPH_TOPICS, STICK_FIGURE, msg_type

LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "fes_layout.json"
#: A graph topic as a Foxglove client names it (absolute).
GRAPH = {"/" + t.lstrip("/"): t for t in GRAPH_TOPICS}
_PART = re.compile(r"^([a-z_][a-z0-9_]*)(?:\[(\d+)\])?$")


def _leaves(tree) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert tree["direction"] in ("row", "column") and 0 < tree["splitPercentage"] < 100
    return _leaves(tree["first"]) + _leaves(tree["second"])


def _field(topic: str, path: str):
    """The value at a message path ('wrench.force.x', 'position[2]') of a default message of the
    topic's type; the index must fit the names of that topic (joints, channels)."""
    obj = msg_type(GRAPH[topic])()
    index = None
    for part in path.split("."):
        m = _PART.match(part)
        assert m, f"{topic}.{path}: bad path part {part!r}"
        name, index = m.group(1), m.group(2)
        assert name in obj.get_fields_and_field_types(), f"{topic}: {type(obj).__name__} has no field {name!r}"
        obj = getattr(obj, name)
    return obj, None if index is None else int(index)


def test_layout_loads_and_names_only_graph_topics_and_fields():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)          # every panel placed, once
    kinds = sorted(p.split("!")[0] for p in panels)
    assert kinds == ["3D", "DiagnosticSummary", "Plot", "Plot", "Plot"]

    three_d = panels["3D!patient"]
    assert list(three_d["topics"]) == ["/" + STICK_FIGURE]
    assert three_d["followTf"] == "ground"                               # the markers' frame
    assert panels["DiagnosticSummary!graph"]["topicToRender"] in GRAPH

    plotted: dict[str, list[str]] = {}
    for pid, cfg in panels.items():
        if not pid.startswith("Plot!"):
            continue
        assert cfg["paths"], pid
        for s in cfg["paths"]:
            topic, _, path = s["value"].partition(".")
            path, _, unit = path.partition(".@")           # a Foxglove function on the field
            assert unit in ("", "degrees"), s["value"]
            assert (unit == "degrees") == (topic == "/joint_states"), s["value"]   # angles in degrees, as every output
            assert cfg["yAxisLabel"] == ("deg" if unit == "degrees" else cfg["yAxisLabel"])
            assert topic in GRAPH, f"{pid}: {topic!r} is not a graph topic"
            value, index = _field(topic, path)
            if index is None:
                assert isinstance(value, float), f"{s['value']} is not a number"
            else:                                    # position[i] of a JointState: the label is name[i]
                names = JOINTS if topic == "/joint_states" else CHANNELS
                assert index < len(names) and s["label"] == names[index], s
            plotted.setdefault(topic, []).append(path)
    assert plotted == {
        "/joint_states": ["position[0]", "position[1]", "position[2]"],
        "/handle_wrench": ["wrench.force.x", "wrench.force.y", "wrench.torque.z"],
        "/stimulation/applied": [f"position[{i}]" for i in range(5)],
    }
