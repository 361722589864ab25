"""Figures of the arm model (matplotlib, Agg canvas; no display needed)."""
from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from arm_model_node.fuzzy import ControlPlane, default_plane


def plot_control_plane(path: str | Path, plane: ControlPlane | None = None,
                       points: int = 41) -> None:
    """Write the paper's Fig. 3: normalised force vs normalised deviation and velocity.

    Surface of the look-up table (Table I's plane, default_plane() unless given) interpolated
    on points x points inputs over [-1, 1]^2; the file type follows path's suffix.
    """
    plane = plane if plane is not None else default_plane()
    axis = np.linspace(-1.0, 1.0, points)
    deviation, velocity = np.meshgrid(axis, axis, indexing="ij")
    force = np.vectorize(plane)(deviation, velocity)
    figure = Figure(figsize=(6.0, 4.5))
    FigureCanvasAgg(figure)
    ax = figure.add_subplot(projection="3d")
    ax.plot_surface(deviation, velocity, force, cmap="viridis", linewidth=0.2, edgecolor="k")
    ax.set_xlabel("normalised deviation (actual - desired)")
    ax.set_ylabel("normalised velocity")
    ax.set_zlabel("normalised force")
    ax.set_title("Arm control plane (Table I, Fig. 3)")
    ax.view_init(elev=25, azim=-130)
    figure.savefig(path, dpi=120)
