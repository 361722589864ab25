"""Every bag under tests/data is what its script makes now (issue 24): the current message
schemas, the rosbag2 metadata naming the file itself (so rosbags opens it as a rosbag2
directory), and, for the graph's bag, the current stick figure (frame ``ground``, 5 markers at
the viewer rate).  A failure here means: regenerate the bag with the script named in it."""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from bags import msgdefs  # noqa: E402
from bags.reader import open_bag  # noqa: E402
from fes_msgs_py.figure import FIGURE_FRAME_ID  # noqa: E402

BAGS = sorted((ROOT / "tests" / "data").glob("*.mcap"))
GRAPH_BAG = ROOT / "tests" / "data" / "graph_pdmr_lockstep_100hz_1p5s.mcap"


def test_the_committed_bags_are_the_three_the_scripts_make():
    assert [b.name for b in BAGS] == ["graph_pdmr_lockstep_100hz_1p5s.mcap", "report_open_loop_50hz_3s.mcap",
                                      "sample_50hz_2s.mcap"]


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_each_topic_carries_the_current_schema(bag):
    for t in open_bag(bag).topics.values():
        assert t.schema_encoding == "ros2msg"
        assert t.schema_text == msgdefs.full_text(t.type), f"{bag.name} {t.topic}: stale {t.type} schema"
        assert t.type_hash == msgdefs.type_hash(t.type), f"{bag.name} {t.topic}: stale type hash"


def _rosbag2_metadata(bag: Path) -> dict:
    return yaml.safe_load(open_bag(bag).metadata["rosbag2"]["serialized_metadata"])


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_the_metadata_names_the_file_itself(bag):
    meta = _rosbag2_metadata(bag)
    assert meta["relative_file_paths"] == [bag.name]
    assert [f["path"] for f in meta["files"]] == [bag.name]
    assert meta["message_count"] == open_bag(bag).message_count > 0


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_rosbags_opens_it_as_a_rosbag2_directory(bag, tmp_path):
    from rosbags.rosbag2 import Reader
    folder = tmp_path / bag.stem
    folder.mkdir()
    shutil.copy(bag, folder / bag.name)
    (folder / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": _rosbag2_metadata(bag)}))
    with Reader(folder) as reader:
        n = sum(1 for _ in reader.messages())
        assert n == reader.message_count == open_bag(bag).message_count
        assert {c.topic for c in reader.connections} == set(open_bag(bag).topics)


def test_the_graph_bag_holds_the_current_stick_figure():
    from bags.reader import deserialize
    reader = open_bag(GRAPH_BAG)
    figures = [deserialize(m.type, m.data) for m in reader.messages(["/plant/stick_figure"])]
    ticks = reader.topics["/joint_states"].count
    assert 0 < len(figures) <= ticks // 4 + 1          # tick 0 and every 40 ms, not every tick
    for fig in figures:
        assert len(fig.markers) == 5
        assert {mk.header.frame_id for mk in fig.markers} == {FIGURE_FRAME_ID}
