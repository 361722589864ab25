"""The study's figures in the manner of the paper's Figs. 7, 8 and 9."""
from __future__ import annotations

from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {"none": ("arm only", "-."), "open_loop": ("open loop", ":"), "chrelms": ("CHRELMS (deficit)", "--"),
         "chrelms_proportional": ("CHRELMS (proportional)", (0, (5, 1, 1, 1))), "pdmr": ("PDMR", "-")}
#: CHRELMS's two readings of Fig. 6(a) (closed_loop.Chrelms `structure`).
CHRELMS_RUNS = ("chrelms", "chrelms_proportional")
JOINTS = ("ankle", "knee", "hip")


def _sticks(ax, arrays: dict, every_s: float = 0.4) -> None:
    t, pts = arrays["t_s"], arrays["points_m"]
    heel, toes = arrays["foot_m"]
    for i in np.flatnonzero(np.isclose(np.mod(t + 1e-9, every_s), 0, atol=1e-6)):
        xs, ys = pts[i, 0::2], pts[i, 1::2]
        ax.plot(xs + 0.6 * t[i], ys, color="0.3", lw=0.8)
        ax.plot([0.6 * t[i] - heel, 0.6 * t[i] + toes], [0.0, 0.0], color="0.3", lw=2.0)   # the foot
    ax.set_aspect("equal")
    ax.set_xlabel("x + 0.6 m/s * t [m]")
    ax.set_ylabel("y [m]")


def fig7(traces: dict, path: Path) -> None:
    names = [n for n in (*CHRELMS_RUNS, "pdmr") if n in traces]
    fig, axes = plt.subplots(2, len(names), figsize=(6 * len(names), 7), squeeze=False)
    for col, name in enumerate(names):
        a = traces[name]
        for j, joint in enumerate(JOINTS):
            axes[0, col].plot(a["t_s"], a["joint_angle_deg"][:, j], label=joint)
        axes[0, col].set_title(f"Fig. 7: {STYLE[name][0]} joint angles")
        axes[0, col].set_xlabel("t [s]")
        axes[0, col].set_ylabel("angle [deg] (+ plantarflexion / flexion / extension)")
        axes[0, col].legend()
        axes[0, col].grid(alpha=0.3)
        _sticks(axes[1, col], a)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig8(traces: dict, path: Path) -> None:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    hbw = next(iter(traces.values()))["half_body_weight_n"]
    for name in ("none", *CHRELMS_RUNS, "pdmr"):
        if name in traces:
            a = traces[name]
            label, ls = STYLE[name]
            ax1.plot(a["t_s"], np.linalg.norm(a["ground_force_n"], axis=1), linestyle=ls, label=label)
            ax2.plot(a["t_s"], np.linalg.norm(a["shoulder_force_n"], axis=1), linestyle=ls, label=label)
    for ax, what in ((ax1, "(a) ground reaction |F| [N]"), (ax2, "(b) shoulder force |F| [N]")):
        ax.axhline(hbw, color="0.5", lw=0.8, label="half body weight")
        ax.set_ylabel(what)
        ax.legend()
        ax.grid(alpha=0.3)
    ax1.set_title("Fig. 8: one side of the body")
    ax2.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig9(traces: dict, path: Path) -> None:
    names = [n for n in CHRELMS_RUNS if n in traces]
    if not names:
        return
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 4 * len(names)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        a = traces[name]
        for j, joint in enumerate(JOINTS):
            ax.plot(a["t_s"], a["deficit_nm"][:, j], label=joint)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set_title(f"Fig. 9: {STYLE[name][0]} moment deficits (+ plantarflexion / flexion / extension)")
        ax.set_ylabel("moment deficit [N m]")
        ax.legend()
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_paper_figures(traces: dict, out: Path) -> list[Path]:
    paths = [out / "fig7_joint_angles.png", out / "fig8_forces.png", out / "fig9_moment_deficits.png"]
    fig7(traces, paths[0])
    fig8(traces, paths[1])
    fig9(traces, paths[2])
    return [p for p in paths if p.exists()]
