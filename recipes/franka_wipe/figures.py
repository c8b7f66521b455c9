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


def _panels(n: int, width: float, height: float):
    """A figure with one panel per item (at most 5 a row), each showing the reference circle."""
    cols = max(1, min(5, n))
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    circle = WipeCircle()
    for ax in axes.ravel()[:n]:
        _circle(ax, circle)
    return fig, axes.ravel()


def _save(fig, axes, n: int, title: str, path: Path) -> None:
    """Blank the unused panels, title the figure and write it to ``path``."""
    for ax in axes[n:]:
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_demos(
    state: np.ndarray,
    corrupted: np.ndarray,
    episode: np.ndarray,
    path: Path,
    title: str = "Franka wiping demonstrations (red: perturbed command)",
) -> None:
    """Fig. 1: one panel per demonstration; frames with an injected perturbation in red."""
    eps = np.unique(episode)
    fig, axes = _panels(len(eps), 2.2, 2.2)
    for ax, ep in zip(axes, eps, strict=False):
        idx = np.flatnonzero(episode == ep)
        xy, bad = state[idx], corrupted[idx].astype(bool)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.2)
        for t in np.flatnonzero(bad):
            seg = xy[t : t + 2]
            ax.plot(seg[:, 0], seg[:, 1], color="red", lw=2.2)
        ax.plot(*xy[0], "o", color="k", ms=3)
        ax.set_title(f"demo {int(ep)}", fontsize=8)
    _save(fig, axes, len(eps), title, path)


def plot_rollouts(paths_by_method: dict[str, list[np.ndarray]], path: Path) -> None:
    """Fig. 2: rollouts of every method over the reference circle (one panel per method)."""
    names = list(paths_by_method)
    fig, axes = _panels(len(names), 2.6, 2.7)
    for ax, name in zip(axes, names, strict=False):
        for xy in paths_by_method[name]:
            xy = np.asarray(xy)
            ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.8, alpha=0.7)
            ax.plot(*xy[0], "o", color="k", ms=2)
        ax.set_title(name, fontsize=7)
    _save(fig, axes, len(names), "Franka wiping rollouts (seed 0, all evaluation starts)", path)
