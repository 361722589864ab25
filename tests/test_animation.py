"""fes-report BAG --animation OUT.gif: the stick figure over time (fes_sim.animation)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageChops

from bags.report import main
from fes_sim.animation import frame_ticks

REPORT_BAG = Path(__file__).parent / "data" / "report_open_loop_50hz_3s.mcap"   # 150 ticks, t = 0 .. 2.98 s


def test_animation_gif_frames_size_and_motion(tmp_path, capsys):
    gif = tmp_path / "run.gif"
    assert main([str(REPORT_BAG), "--animation", str(gif), "--fps", "10"]) == 0
    assert f"wrote {gif} (30 frames, 10 fps)" in capsys.readouterr().out
    im = Image.open(gif)
    assert im.format == "GIF" and im.n_frames == 30 and im.size == (320, 320)   # floor(2.98 * 10) + 1
    assert im.info["duration"] == 100                                           # ms per frame: 10 fps
    im.seek(0)
    first = im.convert("RGB")
    im.seek(im.n_frames - 1)
    last = im.convert("RGB")
    diff = ImageChops.difference(first, last).getbbox()
    assert diff is not None            # the patient moved (and the time label changed)
    # the moved part spans more than the time label: the body rose from the seat
    assert diff[3] - diff[1] > 100, diff


def test_frame_ticks_and_bad_arguments(tmp_path, capsys):
    t = np.arange(150) * 0.02
    idx = frame_ticks(t, 20.0)
    assert len(idx) == 60 and idx == sorted(idx) and idx[0] == 0
    assert np.max(np.abs(t[idx] - np.arange(60) / 20.0)) <= 0.01 + 1e-12      # nearest tick
    with pytest.raises(ValueError, match="fps must be finite and > 0"):
        frame_ticks(t, 0.0)
    assert main([str(REPORT_BAG)]) == 2
    assert "nothing to write: give --out DIR and/or --animation" in capsys.readouterr().err
    assert main([str(REPORT_BAG), "--animation", str(tmp_path / "x.png")]) == 2
    assert "must end in .gif" in capsys.readouterr().err
