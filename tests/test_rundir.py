"""fes-launch's run directory (fes_launch/rundir.py): what a killed run leaves is refused, then emptied."""
from __future__ import annotations

import pytest

from fes_graph.params import ConfigError
from fes_launch.rundir import prepare_log_dir


def test_a_sigkilled_plants_log_spool_is_refused_then_removed_and_the_latch_kept(tmp_path):
    spool = tmp_path / ".plant-log-spool-k3j2"          # fes_plant_node/tick_log.py's, left by a SIGKILL
    spool.mkdir()
    (spool / "t_s.raw").write_bytes(b"\0" * 64)
    (tmp_path / "stimulator_driver.estop").write_text("latched\n")
    with pytest.raises(ConfigError, match=r"holds an earlier run \(\.plant-log-spool-k3j2\)"):
        prepare_log_dir(tmp_path, clean=False)
    assert (spool / "t_s.raw").stat().st_size == 64                 # refused: nothing touched
    prepare_log_dir(tmp_path, clean=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stimulator_driver.estop"]


def test_a_foreign_file_stops_the_cleaning_before_anything_is_removed(tmp_path):
    (tmp_path / "plant_ticks.npz").write_bytes(b"old")
    (tmp_path / "thesis.docx").write_bytes(b"mine")
    with pytest.raises(ConfigError, match=r"not emptied: holds files a run does not write \(thesis\.docx\)"):
        prepare_log_dir(tmp_path, clean=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plant_ticks.npz", "thesis.docx"]
