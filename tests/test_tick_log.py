"""The plant node's per-tick log streamed to disk (fes_plant_node.tick_log.TickLog): the NPZ it
writes is what the old in-memory writer (np.savez of the whole run) wrote, bit for bit, and its
memory stays flat over 10x more ticks; the latency histogram's percentiles."""
from __future__ import annotations

import gc
import tracemalloc
from typing import Callable

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.stimulation import stimulation_command
from fes_plant_node.latency import LatencyHistogram
from fes_plant_node.loop import PlantLoop
from fes_plant_node.plant import Plant
from fes_plant_node.tick_log import LOG_COLUMNS, TickLog, read_plant_log

MS = 1_000_000
KNOWN_TICKS = 250


def known_run(loop: PlantLoop, ticks: int) -> PlantLoop:
    """A realtime run with fake clocks [ns]: a pulse-width ramp on the quadriceps, a growing
    handle load, every 7th applied late (after its tick was logged), every 11th load missing."""
    for k in range(ticks):
        wall = k * 10 * MS
        loop.published(wall)
        stamp = loop.stamp_ns
        if k % 11:
            loop.on_load(ShoulderLoad(0.5 * k, 100.0 + k, -0.01 * k), stamp, wall + 1 * MS)
        pw = min(500.0, 2.0 * k)
        cmd = stimulation_command([0.0, pw, 0.0, 0.0, 0.0], [0.0, 30.0 if pw else 0.0, 0.0, 0.0, 0.0], stamp)
        if k % 7:
            loop.on_applied(cmd, wall + 2 * MS + k)
        loop.advance(wall + 5 * MS)
        if not k % 7:
            loop.on_applied(cmd, wall + 6 * MS + k)       # too late for its tick; timed all the same
    return loop


def _loop(**kw) -> PlantLoop:
    return PlantLoop("realtime", 100.0, device_timeout_s=10.0, **kw)


#: stats of the known run that depend on the wall clock of the test, not on the run
_WALL_STATS = ("wall_s", "realtime_factor")


def test_streamed_log_is_what_the_old_writer_wrote(tmp_path):
    """The old writer was ``np.savez(path, **log_arrays(), stats_json=...)`` of rows kept in memory.
    The streamed NPZ (chunks of 16 rows: 15 spooled, one partial in memory, late latencies set in
    the buffer) holds the same members, dtypes, shapes and bytes as np.savez of the same run kept
    whole in memory (test below: the two are the same).  Checked once against the old code itself
    (its file of this run, made at d784f10) when the writer was replaced; a file of a past model
    cannot stay a golden here, since the plant's bits change with its defaults."""
    loop = known_run(_loop(log_dir=str(tmp_path), log_chunk_rows=16), KNOWN_TICKS)
    (tmp_path / "whole").mkdir()
    whole = known_run(_loop(log_dir=str(tmp_path / "whole"), log_chunk_rows=KNOWN_TICKS + 1), KNOWN_TICKS)
    assert loop.log.flushed_rows == 240 and loop.log.rows == KNOWN_TICKS and whole.log.flushed_rows == 0
    path = tmp_path / "plant.npz"
    loop.write_log(str(path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plant.npz", "whole"]          # spool removed
    reference = tmp_path / "whole" / "savez.npz"
    np.savez(reference, **whole.log_arrays(), stats_json=np.array("{}"))
    cols, stats = read_plant_log(str(path))
    with np.load(reference) as old:
        assert list(cols) == [k for k in old.files if k != "stats_json"] == list(LOG_COLUMNS)
        for name in LOG_COLUMNS:
            assert cols[name].dtype == old[name].dtype and cols[name].shape == old[name].shape, name
            assert cols[name].tobytes() == old[name].tobytes(), name
    assert (cols["latency_ns"] >= 0).sum() == KNOWN_TICKS - 1                   # every tick timed but 0
    exact = {k: v for k, v in whole.stats().items() if k not in _WALL_STATS}
    assert {k: stats[k] for k in exact} == exact
    assert stats["latency_after_flush"] == stats["latency_expired"] == 0


def test_in_memory_and_spooled_logs_are_the_same(tmp_path):
    a = known_run(_loop(log_dir=str(tmp_path), log_chunk_rows=7), 60)
    b = known_run(_loop(log_dir=str(tmp_path), log_chunk_rows=1000), 60)
    assert a.log.flushed_rows == 56 and b.log.flushed_rows == 0
    ca, cb = a.log_arrays(), b.log_arrays()
    assert all(ca[k].tobytes() == cb[k].tobytes() and ca[k].shape == cb[k].shape for k in LOG_COLUMNS)


def test_a_latency_after_its_row_was_spooled_is_counted_not_logged(tmp_path):
    loop = _loop(log_dir=str(tmp_path), log_chunk_rows=2)
    stamps = []
    for k in range(4):
        loop.published(k * 10 * MS)
        stamps.append(loop.stamp_ns)
        loop.advance(k * 10 * MS + 5 * MS)                   # nothing answers in time
    late = stimulation_command([0.0] * 5, [0.0] * 5, stamps[1])
    loop.on_applied(late, 40 * MS)                           # tick 1: rows 0-1 spooled at row 2
    loop.on_applied(stimulation_command([0.0] * 5, [0.0] * 5, stamps[3]), 41 * MS)   # row 3 in memory
    s, cols = loop.stats(), loop.log_arrays()
    assert s["latency_after_flush"] == 1 and s["latency_samples"] == 2
    assert s["latency_max_ms"] == 30.0                       # the late one is in the statistics
    assert cols["latency_ns"].tolist() == [-1, -1, -1, 11 * MS]


def test_a_latency_older_than_the_publish_window_is_counted_expired(tmp_path):
    from fes_plant_node.loop import PUBLISH_WINDOW_TICKS
    loop = _loop(log_dir=str(tmp_path))
    for k in range(PUBLISH_WINDOW_TICKS + 3):
        loop.published(k * 10 * MS)
        loop.advance(k * 10 * MS + 5 * MS)
    loop.on_applied(stimulation_command([0.0] * 5, [0.0] * 5, loop.stamp_epoch_ns + 10 * MS), 99 * 10**9)
    s = loop.stats()
    assert s["latency_expired"] == 1 and s["latency_samples"] == 0
    assert len(loop._published) == PUBLISH_WINDOW_TICKS


def _traced_bytes(step: Callable[[], None], ticks: int) -> int:
    for _ in range(ticks):
        step()
    gc.collect()
    return tracemalloc.get_traced_memory()[0]


def test_log_writer_memory_stays_flat_over_10x_more_ticks(tmp_path):
    log = TickLog(str(tmp_path), chunk_rows=256)
    o = Plant().output()
    row = (0, o.joint_angle_rad, o.joint_rate_rad_s, o.theta_rad, o.hip_m, o.shoulder_m, o.seat_force_n,
           o.ground_reaction_n, o.cop_m, o.cop_ok, (1.0, 2.0, 3.0), np.ones(5), np.ones(5), False, True, -1, 0)
    tracemalloc.start()
    try:
        after_1x = _traced_bytes(lambda: log.append(row), 2_000)
        after_10x = _traced_bytes(lambda: log.append(row), 18_000)
    finally:
        tracemalloc.stop()
    assert log.rows == 20_000 and log.flushed_rows == 19_968
    # the old list of row tuples kept ~1 kB per row: 18 MB for these 18,000 rows
    assert after_10x - after_1x < 16_000, (after_1x, after_10x)
    assert log.column("missed_applied").sum() == 20_000
    log.close()


def test_plant_loop_memory_stays_flat_over_10x_more_ticks(tmp_path):
    """The whole loop (log, publish window, latency histogram): past the window, 10x more ticks
    retain no more memory."""
    loop = _loop(log_dir=str(tmp_path), log_chunk_rows=256)
    k = [0]
    hip0 = loop.out.joint_angle_rad[2]

    def tick() -> None:
        wall = k[0] * 10 * MS
        loop.published(wall)
        # the arms hold the trunk (a PD shoulder moment [N m]): unheld, the seated trunk tips
        # forward from round-off and folds out of the model's range after 10.5 s, ending the run
        o = loop.out
        hold = 200.0 * (o.joint_angle_rad[2] - hip0) + 20.0 * o.joint_rate_rad_s[2]
        loop.on_load(ShoulderLoad(0.0, 0.0, hold), loop.stamp_ns, wall + MS)
        loop.on_applied(stimulation_command([0.0] * 5, [0.0] * 5, loop.stamp_ns), wall + 2 * MS)
        loop.advance(wall + 3 * MS)
        k[0] += 1

    _traced_bytes(tick, 1_200)                     # past PUBLISH_WINDOW_TICKS and a chunk
    tracemalloc.start()
    try:
        after_1x = _traced_bytes(tick, 1_200)
        after_10x = _traced_bytes(tick, 10_800)
    finally:
        tracemalloc.stop()
    assert loop.stats()["ticks"] == 13_200 and loop.stats()["latency_samples"] == 13_199
    assert after_10x - after_1x < 16_000, (after_1x, after_10x)
    loop.log.close()


@settings(deadline=None, max_examples=60)
@given(st.lists(st.integers(0, 10**10), min_size=1, max_size=400), st.sampled_from([0.0, 1.0, 50.0, 99.0, 100.0]))
def test_latency_histogram_percentiles_are_within_its_resolution(samples, q):
    h = LatencyHistogram()
    for v in samples:
        h.add(v)
    exact = float(np.percentile(np.asarray(samples, dtype=float), q)) / 1e6
    assert h.count == len(samples) and h.max_ns == max(samples) and h.min_ns == min(samples)
    assert h.percentile_ms(q) == pytest.approx(exact, rel=1 / 256, abs=1e-6)
    assert min(samples) / 1e6 <= h.percentile_ms(q) <= max(samples) / 1e6


def test_latency_histogram_refuses_a_negative_latency():
    with pytest.raises(ValueError, match=">= 0 ns"):
        LatencyHistogram().add(-1)
