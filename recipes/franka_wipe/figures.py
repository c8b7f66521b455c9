"""The paper's Figs. 1 and 2 for the recipe: demonstrations with perturbed segments in red; rollouts."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from lerobot_env_pacer_wipe.task import WipeCircle  # noqa: E402


def _circle(ax, circle: WipeCircle) -> None:
    ref = circle.point(np.linspace(0, 2 * np.pi, 300))
    ax.plot(ref[:, 0], ref[:, 1], "--", color="0.6", lw=1, label="reference")
    ax.set_aspect("equal")
    pad = circle.radius * 0.6
    ax.set_xlim(circle.center[0] - circle.radius - pad, circle.center[0] + circle.radius + pad)
    ax.set_ylim(circle.center[1] - circle.radius - pad, circle.center[1] + circle.radius + pad)
    ax.tick_params(labelsize=6)


def plot_demos(state: np.ndarray, corrupted: np.ndarray, episode: np.ndarray, path: Path) -> None:
    """Fig. 1: one panel per demonstration; frames with an injected perturbation in red."""
    circle = WipeCircle()
    eps = np.unique(episode)
    cols = min(5, len(eps))
    rows = math.ceil(len(eps) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.2 * rows), squeeze=False)
    for ax, ep in zip(axes.ravel(), eps, strict=False):
        idx = np.flatnonzero(episode == ep)
        xy, bad = state[idx], corrupted[idx].astype(bool)
        _circle(ax, circle)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.2)
        for t in np.flatnonzero(bad):
            seg = xy[t : t + 2]
            ax.plot(seg[:, 0], seg[:, 1], color="red", lw=2.2)
        ax.plot(*xy[0], "o", color="k", ms=3)
        ax.set_title(f"demo {int(ep)}", fontsize=8)
    for ax in axes.ravel()[len(eps) :]:
        ax.axis("off")
    fig.suptitle("Franka wiping demonstrations (red: perturbed command)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_rollouts(paths_by_method: dict[str, list[np.ndarray]], path: Path) -> None:
    """Fig. 2: rollouts of every method over the reference circle (one panel per method)."""
    circle = WipeCircle()
    names = list(paths_by_method)
    cols = min(5, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.7 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        _circle(ax, circle)
        for xy in paths_by_method[name]:
            xy = np.asarray(xy)
            ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.8, alpha=0.7)
            ax.plot(*xy[0], "o", color="k", ms=2)
        ax.set_title(name, fontsize=7)
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    fig.suptitle("Franka wiping rollouts (seed 0, all evaluation starts)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
