"""All curation hyperparameters in one place (paper Table 3, Algorithm 1).

Each hyperparameter is declared exactly once, as a dataclass field made by :func:`param`: its default, its
help text (which maps it to the paper's symbol), its allowed range and its command-line name. The CLI options,
their ``--help`` text and the options table of ``docs/cli.md`` are generated from these declarations
(:func:`iter_params`), and :func:`validate` checks every value against them, so nothing can drift.
Choices the paper leaves open are marked "(not in the paper)".

The defaults are not all the paper's: where the regime benchmark (docs/results/regimes.md) showed the paper's
consensus hurting the policy, the default goes beyond it (the fields tagged "(not in the paper)", and the
paper's own constants lambda_debias, rho_0, eta_0 that the state-conditioned anchor makes unnecessary).
Named presets (:data:`PRESETS`) are sets of field values on top of the defaults: ``paper`` is the paper's
math exactly (Sec. 3.2-3.5, Table 3).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

from pacer_curate.schema import POSITION_TARGET_RATIO

PhaseMethod = Literal["auto", "learned", "time", "aligned", "cyclic"]
PhaseNorm = Literal["global", "per_demo", "quantile"]
ZScore = Literal["paper", "centred"]
Residual = Literal["raw", "pace"]
Tangent = Literal["auto", "state", "action"]
NoSupport = Literal["keep", "widen"]
Anchor = Literal["phase", "state"]
Align = Literal["bin", "nearest"]
GainScope = Literal["global", "per_bin"]
GainFit = Literal["level", "difference"]
ZPool = Literal["median", "residual"]
ActionFrame = Literal["auto", "absolute", "delta"]

SEED_MAX = 2**31 - 1
"""Largest accepted seed: numpy's and torch's generators accept it, and ``seed + task`` stays in range."""


@dataclass(frozen=True)
class Interval:
    """An allowed numeric range, as in scikit-learn's parameter constraints (``None`` = unbounded)."""

    low: float | None = None
    high: float | None = None
    closed: Literal["both", "left", "right", "neither"] = "both"

    def __contains__(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        low_ok = self.low is None or (
            value >= self.low if self.closed in ("both", "left") else value > self.low
        )
        high_ok = self.high is None or (
            value <= self.high if self.closed in ("both", "right") else value < self.high
        )
        return low_ok and high_ok

    def __str__(self) -> str:
        low, high = _number(self.low), _number(self.high)
        if self.high is None:
            return f"{'>=' if self.closed in ('both', 'left') else '>'} {low}"
        if self.low is None:
            return f"{'<=' if self.closed in ('both', 'right') else '<'} {high}"
        left = "[" if self.closed in ("both", "left") else "("
        right = "]" if self.closed in ("both", "right") else ")"
        return f"in {left}{low}, {high}{right}"


def _number(value: float | None) -> str:
    return str(value) if isinstance(value, int | None) else f"{value:g}"


def param(
    default: Any,
    help: str,
    *,
    interval: Interval | None = None,
    cli: str | None = None,
    panel: str = "engine",
) -> Any:
    """Declare one hyperparameter: default, help (the paper's symbol and section), range, CLI name.

    ``cli`` overrides the option name derived from the field name (``tukey_c`` -> ``--tukey-c``);
    ``panel`` groups the option in ``--help`` (``engine`` or ``phase``).
    """
    meta = {"help": help, "interval": interval, "cli": cli, "panel": panel}
    if isinstance(default, type) and dataclasses.is_dataclass(default):  # a nested config: one per instance
        return field(default_factory=default, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class PhaseConfig:
    """Section 3.2: the state-only ranking phase tau = normalise(g_psi(x))."""

    method: PhaseMethod = param(
        "auto",
        "learned: MLP scorer g_psi trained with the pairwise ranking loss (Sec. 3.2); time: the normalised "
        "frame index t / (T_i - 1) of each demo (see --phase-horizon); (not in the paper:) aligned: dynamic "
        "time warping of every demo to a reference demo, for demos that return home or loop; cyclic: the "
        "cycle fraction of the state's dominant oscillation, for periodic tasks; auto: learned when its "
        "quality report is ok (monotone, spread), else a renormalisation, cyclic or aligned (docs/phase.md).",
        panel="phase",
    )
    horizon: int | None = param(
        None,
        "(not in the paper) With --phase-method time: tau = min(t / (HORIZON - 1), 1), e.g. an env's time "
        "limit, so a demo that stops early (a fall) is not stretched to 1. Default: each demo's own length.",
        interval=Interval(2, None),
        panel="phase",
    )
    normalise: PhaseNorm = param(
        "global",
        "(not in the paper) Map g_psi to tau in [0, 1]: global min-max over all frames (keeps partial "
        "progress of demos that stop early), per_demo (every demo spans [0, 1]) or quantile (global, between "
        "the --phase-quantile quantiles, clipped: not stretched by a few outlying frames).",
        panel="phase",
    )
    margin: float = param(
        1.0,
        "Ranking margin m in log(1 + exp(m - (g(x_t) - g(x_t')))) (Sec. 3.2).",
        interval=Interval(0, 100, "right"),
        panel="phase",
    )
    hidden: int = param(
        64,
        "Width of the two hidden layers of g_psi (not in the paper: 'a small neural network').",
        interval=Interval(1, 4096),
        panel="phase",
    )
    steps: int = param(400, "Adam steps on the ranking loss.", interval=Interval(1, 1_000_000), panel="phase")
    pairs_per_step: int = param(
        2048,
        "Pairs (t > t') sampled uniformly within demos per step (not in the paper: it sums all pairs).",
        interval=Interval(1, 1_000_000),
        cli="phase-pairs",
        panel="phase",
    )
    lr: float = param(3e-3, "Adam learning rate of g_psi.", interval=Interval(0, 1, "right"), panel="phase")
    early_stop: float = param(
        0.0,
        "(not in the paper) Stop the ranking loss early once the share of held-out pairs ranked against "
        "time falls by less than this over 25 steps (e.g. 0.002: ~8x fewer steps on easy data, a slightly "
        "less monotone phase, docs/phase.md; at most --phase-steps); 0 = off: all --phase-steps.",
        interval=Interval(0, 1),
        panel="phase",
    )
    quantile: float = param(
        0.01,
        "(not in the paper) With --phase-normalise quantile: tau = 0 and 1 at this and 1 - this quantile of "
        "g_psi over all frames.",
        interval=Interval(0, 0.5, "left"),
        panel="phase",
    )
    min_tau: float = param(
        0.9,
        "(not in the paper) Phase quality: a phase is monotone when the median per-episode Kendall tau "
        "against the frame index is at least this (and at most 20% of episodes fall below it); auto keeps "
        "the learned phase only then.",
        interval=Interval(-1, 1),
        panel="phase",
    )
    min_span: float = param(
        0.8,
        "(not in the paper) Phase quality: a phase is spread when typical demos span at least this share "
        "of the bins; auto keeps the learned phase only then.",
        interval=Interval(0, 1),
        panel="phase",
    )

    def __post_init__(self) -> None:
        validate(self, prefix="phase.")


@dataclass
class CurationConfig:
    """PACER curation hyperparameters; defaults are the paper's (Table 3) where it gives them."""

    phase: PhaseConfig = param(PhaseConfig, "The phase scorer (Sec. 3.2).")
    bins: int = param(96, "Number of equal phase bins B (Sec. 3.3).", interval=Interval(1, 100_000))
    tukey_c: float = param(
        4.685,
        "Tukey biweight cutoff c: w = (1 - (z/c)^2)^2 for z <= c, else 0 (Sec. 3.4).",
        interval=Interval(0, 1000, "right"),
    )
    w_min: float = param(0.02, "Trust floor w_min: w <- max(w, w_min) (Sec. 3.4).", interval=Interval(0, 1))
    eps: float = param(
        1e-6, "epsilon in z = r / (MAD + eps) and y / (||y|| + eps).", interval=Interval(0, 1, "right")
    )
    z_score: ZScore = param(
        "centred",
        "paper: z = r / MAD (Sec. 3.4); centred (not in the paper): z = max(r - median r, 0) / MAD, keeping "
        "inliers near z = 0 whatever the action dimension.",
    )
    residual: Residual = param(
        "raw",
        "raw: r = ||a - alpha_a^(-i)[b]|| (Sec. 3.4); pace (not in the paper): the residual of the action "
        "per unit of phase, so that a demo that is merely faster than the others is not flagged.",
    )
    lambda_debias: float = param(
        1.0,
        "lambda_debias in gamma = 1 - lambda_debias (1 - w): pull toward the LOO anchor alpha_a^(-i)[b] "
        "(Sec. 3.5 step 1).",
        interval=Interval(0, 1),
    )
    rho_0: float = param(
        0.0,
        "rho_0: maximum sideways attenuation rho = rho_0 (1 - w) off the ribbon tangent (Sec. 3.5 step 3; "
        "not in Table 3).",
        interval=Interval(0, 1),
    )
    eta_0: float = param(
        0.0,
        "eta_0: maximum blend eta = eta_0 (1 - w) of the speed toward beta_a[b] (Sec. 3.5 step 4).",
        interval=Interval(0, 1),
    )
    kappa: float = param(
        0.0,
        "kappa: EMA strength kappa_t = kappa (1 - w_t)(1 - w_{t-1}) of the temporal smoothing (Sec. 3.5 "
        "step 5; the schedule is not in the paper; 0 = off).",
        interval=Interval(0, 1, "left"),
    )
    tangent: Tangent = param(
        "auto",
        "Ribbon direction t_dir (Sec. 3.5 step 2): state t_s, action t_a (no sideways attenuation, as the "
        "paper's indicator says), or auto (t_s when the actions are state velocities).",
    )
    no_support: NoSupport = param(
        "keep",
        "(not in the paper) Frames in a bin that no other demo reaches: keep (w = 1, label unchanged, no "
        "evidence either way) or widen (use the nearest bins that other demos reach).",
        cli="no-support-bins",
    )
    action_frame: ActionFrame = param(
        "auto",
        "(not in the paper) The frame the trust and the repair compare actions in: absolute (a as "
        "recorded, Sec. 3.4) or delta (u = a - x, the step asked of the arm from its state; the repaired "
        "label is u* + x), so that demos whose postures differ are not pulled toward each other's; auto: "
        "delta when the actions are position targets of the state (same dimension, median ||a - x|| below "
        f"{POSITION_TARGET_RATIO} of the states' median spread: most LeRobot arms), else absolute. The "
        "ribbon stays of the recorded actions.",
    )
    anchor: Anchor = param(
        "state",
        "phase: the anchor is the LOO median action alpha_a^(-i)[b] of the phase bin (Sec. 3.4); state "
        "(not in the paper): alpha_a^(-i)[b] + G (x - alpha_s^(-i)[b]), conditioned on the state by one "
        "robust linear map G (Tukey IRLS, ridge), so an operator's correction of its own drift is not taken "
        "for a slip.",
    )
    align: Align = param(
        "nearest",
        "(not in the paper) With --anchor state: bin: alpha_a^(-i), alpha_s^(-i) are medians of the other "
        "demos' frames in the bin; nearest: of each other demo's frame nearest in state within "
        "--align-window bins (aligns demos that are ahead or behind in time).",
    )
    align_window: int = param(
        4,
        "(not in the paper) Bins either side searched by --align nearest.",
        interval=Interval(0, 100_000),
    )
    align_max_demos: int = param(
        32,
        "(not in the paper) --align nearest: at most this many other demos vote for a frame (a subset per "
        "bin drawn from --seed where more reach it), so time and memory stay linear in the frames.",
        interval=Interval(1, 1_000_000),
    )
    gain_scope: GainScope = param(
        "global",
        "(not in the paper) With --anchor state: one map G for the task (global) or one per bin "
        "shrunk toward it (per_bin, strength --gain-prior).",
    )
    gain_ridge: float = param(
        0.01,
        "(not in the paper) Ridge of G, relative to the mean eigenvalue of the (robustly scaled) state "
        "deviations' Gram matrix; it shrinks directions the demos barely vary in toward G = 0.",
        interval=Interval(0, 1e6),
    )
    gain_fit: GainFit = param(
        "difference",
        "(not in the paper) Fit G on the deviations themselves (level: da ~ G dx) or on their first "
        "differences within each demo (difference: a constant slip bias and a slow pace cancel, so slip "
        "frames do not bend G).",
    )
    gain_lag: int = param(
        3,
        "(not in the paper) --gain-fit difference: differences over this many frames within each demo "
        "(x_{t+k} - x_t). The state deviations jitter from frame to frame (the other demos' aligned "
        "states); over k frames the operator's correction grows while the jitter does not, so G is less "
        "attenuated (1 = first differences, the default before 2026-12-17).",
        interval=Interval(1, 100_000),
    )
    gain_prior: float = param(
        1.0,
        "(not in the paper) --gain-scope per_bin: shrinkage of G_b toward the global G, relative to the "
        "bin's Gram trace.",
        interval=Interval(0, 1e6),
    )
    detrend_window: int = param(
        41,
        "(not in the paper) Subtract from each residual vector its running median over this many frames of "
        "the demo before judging it (0 = off): slow, demo-wide departures (pace, posture) are not slips; a "
        "slip shorter than half the window keeps its evidence. The trust uses it; the repair has its own "
        "(--repair-detrend-window).",
        interval=Interval(0, 100_000),
    )
    repair_detrend: bool = param(
        True,
        "(not in the paper) Whether the repair judges each residual after subtracting the demo's own "
        "running median of it over --repair-detrend-window frames (its z for the repair's strength, and the "
        "consensus plus that median as the target), so that a demo's slow, deliberate departure from the "
        "others (reach target, posture, amplitude: most real teleoperation) stays in its labels while a "
        "slip is repaired. --no-repair-detrend (the default from 2026-12-17 to 2026-12-24): the repair "
        "judges and repairs against the consensus alone, which pulls such demos' clean labels toward the "
        'other demos (docs/method.md, "Demos that differ on purpose"). The trust w is the same either way.',
    )
    repair_detrend_window: int = param(
        121,
        "(not in the paper) --repair-detrend: frames of the repair's running median. Longer than the trust's "
        "--detrend-window, so that a slip shorter than half of it, with the operator's recovery after it, "
        "keeps its evidence and is repaired (the 41 frames of the trust take in most of a 30-frame slip). "
        "0 = --detrend-window: the repair uses the trust's own detrended residual (the default before "
        "2026-12-17).",
        interval=Interval(0, 100_000),
    )
    z_deadzone: float = param(
        2.0,
        "(not in the paper) w = Tukey_c(max(z - z0, 0)) with z0 = this: frames within z0 robust SDs above "
        "the others' median residual keep w = 1, so ordinary variation is not penalised (0 = the paper's "
        "Tukey).",
        interval=Interval(0, 1000),
    )
    repair_deadzone: float = param(
        0.0,
        "(not in the paper) Dead zone z0_r of the repair's strength alone: the label is pulled toward the "
        "anchor by gamma = 1 - lambda_debias (1 - w_r), w_r = max(Tukey_c(max(z - z0_r, 0)), w_min), while "
        "the trust w keeps --z-deadzone; so the repair follows the evidence from z = 0 and the weights stay "
        "calibrated (setting it to --z-deadzone gives w_r = w, the default before 2026-12-16).",
        interval=Interval(0, 1000),
    )
    repair_tukey_c: float = param(
        3.0,
        "(not in the paper) Cutoff c_r of the repair's strength alone: w_r = max(Tukey_{c_r}(max(z - z0_r, "
        "0)), w_min); a smaller c_r pulls a label with the same evidence further toward the anchor, while "
        "the trust w keeps --tukey-c (set it equal to --tukey-c for the repair strength of Sec. 3.5, as "
        "--preset paper does; 4.685 was the default before 2026-12-17).",
        interval=Interval(0, 1000, "right"),
    )
    pace_window: int = param(
        41,
        "(not in the paper) Model each demo's own local pace before judging it: the anchor becomes "
        "(1 + rho_t) alpha + G dx with rho_t the running median, over this many frames of the demo, of the "
        "residual's projection on alpha (0 = off). A demo that is merely faster is not flagged.",
        interval=Interval(0, 100_000),
    )
    baseline_exclude: float = param(
        0.0,
        "(not in the paper) Frames whose first-pass z (before --pace-window / --detrend-window) exceeds "
        "this are left out of the demo's own running medians, so that dense or long slips do not become the "
        "baseline they are judged against (0 = every frame counts).",
        interval=Interval(0, 1000),
    )
    z_window: int = param(
        5,
        "(not in the paper) Pool the evidence over this many neighbouring frames of the demo (1 = per frame, "
        "as in the paper); see --z-pool.",
        interval=Interval(1, 100_000),
    )
    z_pool: ZPool = param(
        "median",
        "(not in the paper) median: running median of z over --z-window frames (an isolated noisy frame is "
        "ignored, a slip at least half a window long is down-weighted as a whole); residual: z of the norm "
        "of the window's mean residual vector (a matched filter for a constant slip bias).",
    )
    leave_one_out: bool = param(
        True,
        "Judge each frame against the other demos only (I_b^(-i), Sec. 3.4); --no-leave-one-out is the "
        "ablation where a demo votes for itself.",
    )
    seed: int = param(
        0,
        "Seed of every random choice (the phase scorer's init and pair sampling).",
        interval=Interval(0, SEED_MAX),
    )

    def __post_init__(self) -> None:
        if isinstance(self.phase, dict):
            self.phase = PhaseConfig(**self.phase)
        validate(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> CurationConfig:
        """The inverse of :meth:`to_dict` (e.g. curation.json's ``hyperparameters``); unknown keys fail."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown curation hyperparameters {unknown}; known: {sorted(known)}")
        return cls(**values)

    @classmethod
    def from_preset(cls, preset: str = "default", **overrides: Any) -> CurationConfig:
        """The named preset (:data:`PRESETS`) with ``overrides`` on top (``phase`` may be a dict)."""
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
        values = _merge(PRESETS[preset], overrides)
        return cls(**values)


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "recovery": {},  # the default's name while it was under evaluation (recipes and docs/results use it)
    "paper": {
        "z_score": "paper",
        "action_frame": "absolute",
        "lambda_debias": 0.5,
        "rho_0": 0.5,
        "eta_0": 0.5,
        "anchor": "phase",
        "align": "bin",
        "align_window": 4,
        "gain_scope": "global",
        "gain_fit": "level",
        "gain_ridge": 0.1,
        "gain_prior": 1.0,
        "gain_lag": 1,
        "detrend_window": 0,
        "repair_detrend": False,
        "z_deadzone": 0.0,
        "repair_deadzone": 0.0,
        "repair_tukey_c": 4.685,
        "pace_window": 0,
        "baseline_exclude": 0.0,
        "z_window": 1,
        "z_pool": "median",
        "residual": "raw",
        "tangent": "auto",
        "no_support": "keep",
        "leave_one_out": True,
        "phase": {"method": "learned", "normalise": "global", "early_stop": 0.0},
    },
}
"""Named sets of field values applied on top of the dataclass defaults (``--preset``). ``default`` is what
the dataclass defaults say: the state-conditioned, temporally pooled, calibrated consensus of
pacer_curate/consensus.py (not in the paper; chosen on the regime benchmark, docs/results/regimes.md);
``recovery`` is its earlier name and stays an alias; ``paper`` is the paper's math exactly (Sec. 3.2-3.5
with Table 3's constants)."""


def _merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    merged = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for key, value in overrides.items():
        if key == "phase" and isinstance(value, PhaseConfig):
            value = dataclasses.asdict(value)
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key].update(value)
        else:
            merged[key] = value
    return merged


def repaired_labels_need_weights(hyperparameters: dict[str, Any]) -> bool:
    """Whether a policy trained on ``pacer.action`` should also weight its loss by ``pacer.weight``.

    The paper trains w * Huber(f(x) - y*) (Sec. 3.5) on labels it pulls only part of the way to the anchor
    (``lambda_debias = 0.5``): a distrusted label is still half the operator's slip, so its weight matters.
    When the repair replaces distrusted labels outright (``lambda_debias = 1``, the default; not in the paper)
    the label of a down-weighted frame is the consensus command at that state, often the correction back to
    the path, and weighting it down again throws that correction away. On the regime benchmark unit weights
    on the default's labels beat the weighted loss on every seed set (docs/results/regimes.md), so this is
    what ``--policy.type=pacer`` does when ``use_weights`` is left unset. ``hyperparameters`` is a
    curation.json's ``hyperparameters`` (or :meth:`CurationConfig.to_dict`); a record without
    ``lambda_debias`` keeps the weights.
    """
    return float(hyperparameters.get("lambda_debias", 0.0)) < 1.0


# ----------------------------------------------------------------------------------- declarations, checks


@dataclass(frozen=True)
class ParamSpec:
    """One declared hyperparameter as the CLI and the docs see it."""

    path: str  # "bins", "phase.steps"
    option: str  # "--bins", "--phase-steps"
    type: Any  # the field's annotation, resolved (int, float, bool, Literal[...], int | None)
    default: Any
    help: str
    interval: Interval | None
    panel: str

    def describe(self) -> str:
        """The help text with the allowed range, as ``--help`` and docs/cli.md show it."""
        return self.help + (f" Allowed: {self.interval}." if self.interval is not None else "")

    @property
    def choices(self) -> tuple[str, ...] | None:
        return typing.get_args(self.type) if typing.get_origin(self.type) is Literal else None


def iter_params(cls: type = CurationConfig, prefix: str = "") -> Iterator[ParamSpec]:
    """Every leaf hyperparameter of ``cls`` (nested configs as ``phase.*``), in declaration order."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            yield from iter_params(kind, f"{prefix}{f.name}.")
            continue
        yield ParamSpec(
            f"{prefix}{f.name}",
            _option_name(f, prefix),
            kind,
            f.default,
            f.metadata["help"],
            f.metadata["interval"],
            f.metadata["panel"],
        )


def _option_name(f: dataclasses.Field, prefix: str) -> str:
    return "--" + (f.metadata.get("cli") or f"{prefix}{f.name}".replace(".", "-").replace("_", "-"))


def _type_ok(value: Any, kind: Any) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if typing.get_origin(kind) is Literal:
        return value in typing.get_args(kind)
    args = typing.get_args(kind)  # Optional[int] and friends
    if type(None) in args:
        return value is None or any(_type_ok(value, a) for a in args if a is not type(None))
    return isinstance(value, kind)


_TYPE_WORDS = {int: "an integer", float: "a number", bool: "true or false", int | None: "an integer"}


def validate(config: Any, prefix: str = "") -> None:
    """Check every declared field of a config dataclass against its type and interval.

    Raises ValueError with one line naming the option, the value, what is allowed, and the field.
    """
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        kind, value = hints[f.name], getattr(config, f.name)
        if dataclasses.is_dataclass(kind):
            continue  # validated by its own __post_init__
        option = _option_name(f, prefix)
        if not _type_ok(value, kind):
            choices = typing.get_args(kind) if typing.get_origin(kind) is Literal else None
            allowed = f"one of {', '.join(choices)}" if choices else _TYPE_WORDS.get(kind, str(kind))
            raise ValueError(f"{option} {value!r} is not allowed: must be {allowed} ({prefix}{f.name})")
        interval = f.metadata.get("interval")
        if interval is not None and value is not None and value not in interval:
            raise ValueError(f"{option} {value!r} is out of range: must be {interval} ({prefix}{f.name})")


def options_markdown() -> str:
    """The hyperparameter table of docs/cli.md, generated from the declarations (``make docs``)."""
    rows = ["| option | field = default | `--preset paper` | meaning |", "|---|---|---|---|"]
    for spec in iter_params():
        paper: Any = PRESETS["paper"]
        for key in spec.path.split("."):
            paper = paper.get(key, spec.default) if isinstance(paper, dict) else spec.default
        paper_cell = "same" if paper == spec.default else f"`{paper!r}`"
        option = f"{spec.option}/--no-{spec.option[2:]}" if spec.type is bool else spec.option
        if spec.choices:
            option += " " + "\\|".join(spec.choices)
        meaning = spec.describe().replace("|", "\\|")
        rows.append(f"| `{option}` | `{spec.path}` = `{spec.default!r}` | {paper_cell} | {meaning} |")
    return "\n".join(rows) + "\n"
