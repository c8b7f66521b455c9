"""Short biased action perturbations: an operator slip-up model (paper Sec. 4, "Hopper demonstrations").

A perturbation segment starts at a random step, lasts a few steps, and adds a constant offset of random sign
to one or two randomly chosen joints; the perturbed action is clipped to the action bounds. Segments are
biased (constant within a segment), not white noise, and short relative to an episode, so the task structure
survives while the joint behaviour changes locally. The same model drives the demonstrations' corruptions
and the test-time "perturbed" evaluation setting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PerturbationSpec:
    """Parameters of the segment process.

    rate: expected number of segment starts per 1000 steps (a per-step start hazard of rate / 1000).
    min_len, max_len: segment length in steps, uniform in [min_len, max_len].
    magnitude: (lo, hi) range of the absolute offset added to each perturbed joint.
    max_joints: each segment perturbs between 1 and max_joints distinct joints.
    """

    rate: float = 4.0
    min_len: int = 10
    max_len: int = 25
    magnitude: tuple[float, float] = (0.5, 1.0)
    max_joints: int = 2

    def __post_init__(self) -> None:
        if self.rate < 0:
            raise ValueError(f"perturbation rate must be >= 0, got {self.rate}")
        if not 1 <= self.min_len <= self.max_len:
            raise ValueError(f"need 1 <= min_len <= max_len, got {self.min_len}, {self.max_len}")
        if not 0 <= self.magnitude[0] <= self.magnitude[1]:
            raise ValueError(f"need 0 <= magnitude lo <= hi, got {self.magnitude}")
        if self.max_joints < 1:
            raise ValueError(f"max_joints must be >= 1, got {self.max_joints}")


class ActionPerturber:
    """Per-episode perturbation process: `reset(rng)` at episode start, then `apply` at each step."""

    def __init__(self, spec: PerturbationSpec, low: np.ndarray, high: np.ndarray) -> None:
        self.spec = spec
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.rng = np.random.default_rng(0)
        self._left = 0
        self._offset = np.zeros_like(self.low)

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._left = 0
        self._offset = np.zeros_like(self.low)

    def _maybe_start(self) -> None:
        s = self.spec
        if self.rng.random() >= s.rate / 1000.0:
            return
        d = self.low.shape[0]
        n = int(self.rng.integers(1, min(s.max_joints, d) + 1))
        joints = self.rng.choice(d, size=n, replace=False)
        self._offset = np.zeros(d)
        self._offset[joints] = self.rng.choice([-1.0, 1.0], size=n) * self.rng.uniform(*s.magnitude, size=n)
        self._left = int(self.rng.integers(s.min_len, s.max_len + 1))

    def apply(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Return (executed action, whether this step is perturbed)."""
        action = np.clip(np.asarray(action, dtype=np.float64), self.low, self.high)
        if self._left == 0:
            self._maybe_start()
        if self._left == 0:
            return action, False
        self._left -= 1
        return np.clip(action + self._offset, self.low, self.high), True
