"""The wiping task: a reference circle on the table and the path metrics of Table 2 (paper Sec. 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WipeCircle:
    """Reference circle, traversed counter-clockwise from ``start_angle`` over ``arc_fraction`` of a loop.

    A demonstration covers slightly less than one loop (default 0.9) so that the state (x, y) alone orders
    progress: the first and last states are 36 degrees apart instead of coinciding, and a state-only phase
    g(x) can increase monotonically along the path (see docs/results/franka_wipe.md, "The loop seam").
    ``arc_fraction=1`` is the full circle of the paper's Fig. 1 (start = end): the paper's learned phase
    cannot order it, a phase that uses the frame order can (pacer-curate ``--phase-method auto``).
    """

    center: tuple[float, float] = (0.5, 0.0)
    radius: float = 0.15
    start_angle: float = -np.pi / 2
    arc_fraction: float = 0.9

    def __post_init__(self) -> None:
        if self.radius <= 0:
            raise ValueError(f"radius must be > 0 (got {self.radius})")
        if not 0.0 < self.arc_fraction <= 1.0:
            raise ValueError(
                f"arc_fraction must be in (0, 1] (got {self.arc_fraction}): more than one loop revisits "
                "every state, which the state (x, y) cannot tell apart without a lap counter"
            )

    @property
    def arc(self) -> float:
        """Swept angle of one demonstration (radians)."""
        return 2 * np.pi * self.arc_fraction

    def point(self, angle: np.ndarray | float) -> np.ndarray:
        """(..., 2) points of the circle at ``angle`` (radians)."""
        angle = np.asarray(angle, dtype=np.float64)
        return np.stack(
            [self.center[0] + self.radius * np.cos(angle), self.center[1] + self.radius * np.sin(angle)], -1
        )

    def tangent(self, angle: np.ndarray | float) -> np.ndarray:
        """(..., 2) unit counter-clockwise tangents at ``angle``."""
        angle = np.asarray(angle, dtype=np.float64)
        return np.stack([-np.sin(angle), np.cos(angle)], -1)

    def radial_deviation(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) of each (x, y) from the circle: | ||p - c|| - R |."""
        rel = np.asarray(xy, dtype=np.float64) - np.asarray(self.center)
        return np.abs(np.linalg.norm(rel, axis=-1) - self.radius)

    def swept_angle(self, xy: np.ndarray) -> np.ndarray:
        """Unwrapped counter-clockwise angle swept from ``start_angle`` along a path (T, 2)."""
        rel = np.asarray(xy, dtype=np.float64) - np.asarray(self.center)
        ang = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        start = np.angle(np.exp(1j * (ang[0] - self.start_angle)))  # offset of the first state, in (-pi, pi]
        return ang - ang[0] + start


def path_metrics(circle: WipeCircle, xy: np.ndarray) -> dict[str, float]:
    """RMSE and MaxDev (m) of a path from the reference circle, and its progress (fraction of the arc)."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) == 0:
        raise ValueError(f"path must be (T, 2) end-effector positions, got shape {xy.shape}")
    dev = circle.radial_deviation(xy)
    progress = float(circle.swept_angle(xy).max() / circle.arc)
    return {"rmse": float(np.sqrt(np.mean(dev**2))), "max_dev": float(dev.max()), "progress": progress}
