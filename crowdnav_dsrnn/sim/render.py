"""Figures of CrowdSim episodes in the style of the paper's Fig. 4 (matplotlib, imported lazily).

Humans are circles (blue inside the robot's FoV, red outside; static group members hatched),
the robot is a yellow disk with a red heading arrow, the goal a red star, the FoV borders dashed
lines, and past positions fading trajectories. Frames are the snapshots returned by
:meth:`crowdnav_dsrnn.sim.batch.BatchCrowdSim.snapshot`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

ARENA_LIMIT = 7.0


def pyplot():
    """matplotlib.pyplot, on the headless Agg backend unless a display is there (the project's one
    place that picks a backend; every figure and GIF imports pyplot through it)."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg") and not _has_display():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def draw_frame(ax, frames: Sequence[dict], index: int = -1, title: str | None = None,
               trail: int | None = None) -> None:
    """Draw frame ``index`` of an episode with the trajectories up to it on ``ax``."""
    from matplotlib.patches import Circle

    frame = frames[index]
    upto = frames[: (index % len(frames)) + 1]
    if trail is not None:
        upto = upto[-trail:]
    ax.clear()
    ax.set_xlim(-ARENA_LIMIT, ARENA_LIMIT)
    ax.set_ylim(-ARENA_LIMIT, ARENA_LIMIT)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")

    robot_path = np.array([f["robot_pos"] for f in upto])
    ax.plot(robot_path[:, 0], robot_path[:, 1], "-", color="goldenrod", lw=1.5, zorder=2)
    n_h = len(frame["human_pos"])
    if n_h and len(upto) > 1 and "human_slots" in frame:
        # Recorded people come and go: each person's trail, by slot, since it last entered (a slot
        # takes a new person only after an empty step).
        for j, slot in enumerate(frame["human_slots"]):
            path = []
            for f in reversed(upto):
                where = np.flatnonzero(f["human_slots"] == slot)
                if not len(where):
                    break
                path.append(f["human_pos"][where[0]])
            if len(path) > 1 and not frame["human_static"][j]:
                path = np.asarray(path)
                ax.plot(path[:, 0], path[:, 1], "-", color="0.6", lw=0.8, zorder=1)
    elif n_h and len(upto) > 1 and all(len(f["human_pos"]) == n_h for f in upto):
        human_paths = np.stack([f["human_pos"] for f in upto])  # (T, n, 2)
        for j in range(n_h):
            if not frame["human_static"][j]:
                ax.plot(human_paths[:, j, 0], human_paths[:, j, 1], "-", color="0.6", lw=0.8, zorder=1)

    for j in range(n_h):
        visible = bool(frame["human_visible"][j])
        color = "tab:blue" if visible else "tab:red"
        ax.add_patch(Circle(frame["human_pos"][j], frame["human_radius"][j], fill=False, color=color, lw=1.5,
                            hatch="///" if frame["human_static"][j] else None, zorder=3))
        if "human_aware" in frame and frame["human_aware"][j]:
            # A human who sees the robot (humans.awareness visible / attentive) and avoids it: a dot.
            ax.plot(*frame["human_pos"][j], marker="o", markersize=3, color=color, zorder=3)
    rx, ry = frame["robot_pos"]
    r = frame["robot_radius"]
    ax.add_patch(Circle((rx, ry), r, color="gold", ec="black", zorder=4))
    th = frame["robot_theta"]
    ax.arrow(rx, ry, 1.5 * r * math.cos(th), 1.5 * r * math.sin(th), color="red", width=0.03,
             head_width=0.15, length_includes_head=True, zorder=5)
    ax.plot(*frame["goal"], marker="*", color="red", markersize=15, zorder=4, linestyle="none")
    fov = frame["fov"]
    if fov < 2 * math.pi - 1e-9:
        for side in (-1.0, 1.0):
            a = frame.get("view_theta", th) + side * fov / 2.0
            ax.plot([rx, rx + 20 * math.cos(a)], [ry, ry + 20 * math.sin(a)], "--", color="0.3", lw=1.0, zorder=2)
    label = f"t = {frame['time']:.2f} s"
    ax.set_title(f"{title}   {label}" if title else label, fontsize=10)


def save_png(frames: Sequence[dict], path: str | Path, title: str | None = None, index: int = -1) -> Path:
    """Write one frame (default: the last, with the full trajectories) as a PNG."""
    plt = pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 6))
    draw_frame(ax, frames, index, title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_gif(frames: Sequence[dict], path: str | Path, title: str | None = None, fps: float = 4.0,
             stride: int = 1, trail: int | None = None) -> Path:
    """Write an episode as an animated GIF (Pillow writer)."""
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    indices = list(range(0, len(frames), max(1, stride)))
    if indices[-1] != len(frames) - 1:
        indices.append(len(frames) - 1)
    fig, ax = plt.subplots(figsize=(5, 5))

    def update(k):
        draw_frame(ax, frames, indices[k], title, trail)
        return []

    anim = FuncAnimation(fig, update, frames=len(indices), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return path


def frame_to_array(config, frames: Sequence[dict]) -> np.ndarray:
    """The current frame as an RGB array (H, W, 3) uint8 (Gymnasium ``rgb_array`` mode)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_frame(ax, frames, -1)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb


def show_frame(config, frames: Sequence[dict], fig=None, pause: float = 0.05):
    """Show the current frame in a window (Gymnasium ``human`` mode)."""
    import matplotlib.pyplot as plt

    if fig is None:
        fig, _ = plt.subplots(figsize=(6, 6))
    draw_frame(fig.axes[0], frames, -1)
    plt.pause(pause)
    return fig


def plot_trajectories(ax, episodes: dict[str, Sequence[dict]], title: str | None = None) -> None:
    """Overlay the robot trajectories of several methods on the same test case (paper Fig. 7).

    ``episodes`` maps a method label to its frames; humans are drawn from the first method's
    frames (they ignore the robot, so they move identically for every method).
    """
    from matplotlib.patches import Circle

    first = next(iter(episodes.values()))
    draw_frame(ax, first, -1, title)
    for child in list(ax.patches):
        if isinstance(child, Circle) and child.get_facecolor()[:3] == (1.0, 0.843137, 0.0):
            child.remove()
    colors = ["tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "black"]
    for (label, frames), color in zip(episodes.items(), colors):
        path = np.array([f["robot_pos"] for f in frames])
        ax.plot(path[:, 0], path[:, 1], "-", color=color, lw=2, label=f"{label} ({frames[-1]['time']:.1f} s)")
        ax.plot(path[-1, 0], path[-1, 1], "o", color=color)
    ax.legend(loc="upper left", fontsize=8)
