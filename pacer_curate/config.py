"""All PACER hyperparameters in one place (paper Table 3, Algorithm 1).

Every field maps to a symbol of the paper; ``docs/method.md`` has the full table.
Choices the paper leaves open are marked "(not in the paper)".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

PhaseMethod = Literal["learned", "time"]
PhaseNorm = Literal["global", "per_demo"]
ZScore = Literal["paper", "centred"]
Residual = Literal["raw", "pace"]
Tangent = Literal["auto", "state", "action"]
NoSupport = Literal["keep", "widen"]


@dataclass
class PhaseConfig:
    """Section 3.2: the state-only ranking phase tau = normalise(g_psi(x))."""

    method: PhaseMethod = "learned"
    """``learned``: MLP scorer g_psi trained with the pairwise ranking loss;
    ``time``: normalised frame index t / (T_i - 1) of each demo (see ``horizon``)."""
    horizon: int | None = None
    """(not in the paper) With ``method="time"``: tau = t / (horizon - 1), clipped to 1, e.g. an env's time
    limit, so a demo that stops early (a fall) is not stretched to 1. None: each demo's own length."""
    normalise: PhaseNorm = "global"
    """(not in the paper) ``global`` min-max over all frames keeps partial progress of demos that stop early;
    ``per_demo`` stretches every demo to span [0, 1]."""
    margin: float = 1.0
    """Ranking margin m in log(1 + exp(m - (g(x_t) - g(x_t'))))."""
    hidden: int = 64
    """Width of the two hidden layers of g_psi (not in the paper: "a small neural network")."""
    steps: int = 400
    """Adam steps of the ranking loss."""
    pairs_per_step: int = 2048
    """Pairs (t > t') sampled uniformly within demos per step (not in the paper: it sums all O(T^2) pairs)."""
    lr: float = 3e-3
    """Adam learning rate of g_psi."""


@dataclass
class CurationConfig:
    """PACER curation hyperparameters; defaults are the paper's (Table 3) where it gives them."""

    phase: PhaseConfig = field(default_factory=PhaseConfig)
    bins: int = 96
    """Number of equal phase bins B (Sec. 3.3)."""
    tukey_c: float = 4.685
    """Tukey biweight cutoff c (Sec. 3.4)."""
    w_min: float = 0.02
    """Trust floor w_min (Sec. 3.4)."""
    eps: float = 1e-6
    """epsilon in z = r / (MAD + eps) and in y / (||y|| + eps)."""
    z_score: ZScore = "paper"
    """``paper``: z = r / MAD (Sec. 3.4).
    ``centred`` (not in the paper): z = max(r - median r, 0) / MAD,
    which keeps inliers near z = 0 whatever the action dimension."""
    residual: Residual = "raw"
    """``raw``: r = ||a - alpha_a^(-i)||. ``pace`` (not in the paper): residuals of the action per unit of
    phase, so that a demo that is merely faster than the others is not mistaken for a corrupted one."""
    lambda_debias: float = 0.5
    """lambda_debias in gamma = 1 - lambda (1 - w) (Sec. 3.5 step 1)."""
    rho_0: float = 0.5
    """Maximum sideways attenuation rho_0 (Sec. 3.5 step 3; not in Table 3, chosen as 0.5, see docs)."""
    eta_0: float = 0.5
    """Maximum speed blend eta_0 toward beta_a[b] (Sec. 3.5 step 4)."""
    kappa: float = 0.0
    """EMA strength: kappa_{i,t} = kappa (1 - w_t)(1 - w_{t-1}) (Sec. 3.5 step 5; the schedule is not in
    the paper)."""
    tangent: Tangent = "auto"
    """Ribbon direction t_dir: ``state`` t_s, ``action`` t_a (no sideways attenuation, as the paper's
    indicator says), or ``auto``: t_s when the action lives in the state's velocity space (same dimension
    and actions aligned with state finite differences), else t_a."""
    no_support: NoSupport = "keep"
    """(not in the paper) frames of a bin that no other demo reaches: ``keep`` (w = 1, label unchanged, no
    evidence either way) or ``widen`` (use the nearest bins that other demos do reach)."""
    leave_one_out: bool = True
    """(ablation switch) False: every frame is judged against the statistics of *all* demos of its bin,
    its own included (the demo votes for itself); the paper's method is True."""
    seed: int = 0
    """Seed of every random choice (the phase scorer's init and pair sampling)."""

    def __post_init__(self) -> None:
        if isinstance(self.phase, dict):
            self.phase = PhaseConfig(**self.phase)
        checks = [
            (self.bins >= 1, "bins must be >= 1"),
            (self.tukey_c > 0, "tukey_c must be > 0"),
            (0.0 <= self.w_min <= 1.0, "w_min must be in [0, 1]"),
            (self.eps > 0, "eps must be > 0"),
            (0.0 <= self.lambda_debias <= 1.0, "lambda_debias must be in [0, 1]"),
            (0.0 <= self.rho_0 <= 1.0, "rho_0 must be in [0, 1]"),
            (0.0 <= self.eta_0 <= 1.0, "eta_0 must be in [0, 1]"),
            (0.0 <= self.kappa < 1.0, "kappa must be in [0, 1)"),
            (self.phase.steps >= 0, "phase.steps must be >= 0"),
            (self.phase.margin > 0, "phase.margin must be > 0"),
            (self.phase.horizon is None or self.phase.horizon >= 2, "phase.horizon must be >= 2 frames"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid CurationConfig: {message}")
        for name, allowed in [
            ("z_score", ZScore),
            ("residual", Residual),
            ("tangent", Tangent),
            ("no_support", NoSupport),
        ]:
            if getattr(self, name) not in allowed.__args__:
                raise ValueError(f"invalid CurationConfig: {name} must be one of {allowed.__args__}")
        if self.phase.method not in PhaseMethod.__args__ or self.phase.normalise not in PhaseNorm.__args__:
            raise ValueError(
                "invalid CurationConfig: phase.method must be learned|time, phase.normalise global|per_demo"
            )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
