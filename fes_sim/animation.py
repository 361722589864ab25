"""The stick figure over time as an animated GIF (matplotlib FuncAnimation, pillow writer; Agg).

Drawn from ``fes_msgs_py.figure`` (the geometry of the ``plant/stick_figure`` markers), seen
from the patient's right: the ground frame's x (forward) to the right, z (up) upwards; the
floor (z = 0), the seat block, the foot, the body chain ankle -> knee -> hip -> shoulder with
its joints, and the time.  Frames are taken every 1/fps s of the run (the nearest tick), so a
run of T s gives floor(T fps) + 1 frames played at fps.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from fes_msgs_py.figure import Box, FigureDims, stick_figure

#: Default frame rate of the GIF [frames per s of the run, played in real time].
DEFAULT_FPS = 20.0


def frame_ticks(t_s: np.ndarray, fps: float) -> list[int]:
    """Tick index of every frame: the tick nearest to t_0 + k / fps, k = 0 .. floor((t_end - t_0) fps)."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        raise ValueError(f"an animation needs at least 2 ticks, got {t.size}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be finite and > 0, got {fps!r}")
    wanted = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1) / fps
    return np.clip(np.searchsorted(t, wanted - 0.5 * np.min(np.diff(t))), 0, t.size - 1).tolist()


def _rect(box: Box, **style) -> Rectangle:
    (cx, _, cz), (sx, _, sz) = box.center_m, box.size_m
    return Rectangle((cx - sx / 2, cz - sz / 2), sx, sz, **style)


def write_animation(t_s: np.ndarray, joint_angle_rad: np.ndarray, dims: FigureDims, path: str | Path, *,
                    fps: float = DEFAULT_FPS, title: str = "", size_in: float = 4.0, dpi: int = 80) -> int:
    """Write the GIF of the poses joint_angle_rad (n, 3) [rad] at times t_s (n,) [s] to path;
    returns the number of frames.  The image is size_in * dpi pixels square."""
    idx = frame_ticks(t_s, fps)
    figs = [stick_figure(joint_angle_rad[k], dims) for k in idx]
    fig = Figure(figsize=(size_in, size_in), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.16, 0.13, 0.8, 0.78))
    first = figs[0]
    ax.add_patch(_rect(first.floor, color="0.6"))
    if first.seat is not None:
        ax.add_patch(_rect(first.seat, color=(0.55, 0.35, 0.2), alpha=0.6))
    ax.plot(first.foot_m[:, 0], first.foot_m[:, 2], "-", color="0.2", lw=2.0)
    body, = ax.plot([], [], "-", color=(0.1, 0.3, 0.9), lw=3.0, solid_capstyle="round")
    joints, = ax.plot([], [], "o", color=(0.9, 0.2, 0.1), ms=5)
    label = ax.text(0.03, 0.95, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.set_xlim(-0.8, 0.8)
    ax.set_ylim(-0.05, 1.75)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m] (forward)")
    ax.set_ylabel("z [m] (up)")
    if title:
        ax.set_title(title, fontsize=7)

    def draw(n: int):
        p = figs[n].body_m
        body.set_data(p[:, 0], p[:, 2])
        joints.set_data(p[:, 0], p[:, 2])
        label.set_text(f"t = {t_s[idx[n]]:.2f} s")
        return body, joints, label

    FuncAnimation(fig, draw, frames=len(figs), blit=False).save(str(path), writer=PillowWriter(fps=fps))
    return len(figs)
