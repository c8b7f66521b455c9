"""The PACER curation pipeline in one place: phase -> ribbon -> trust -> repair (paper Algorithm 1).

:func:`curate` is the whole method on arrays; reading and writing LeRobot datasets is in
:mod:`pacer_curate.dataset_io` and the CLI. Each task (group) gets its own phase and consensus.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np

from pacer_curate import trust
from pacer_curate.config import CurationConfig
from pacer_curate.consensus import consensus_weight, curate_consensus, uses_consensus
from pacer_curate.frame import choose_action_frame
from pacer_curate.phase import estimate_phase_report, phase_rate
from pacer_curate.repair import choose_tangent, ema_smooth, pseudo_labels, row_blocks
from pacer_curate.ribbon import Ribbon, assign_bins, compute_ribbon, state_speed
from pacer_curate.schema import LOW_TRUST
from pacer_curate.trust import (
    LooStats,
    StatsFn,
    loo_statistics,
    pooled_statistics,
    robust_z,
    widen_support,
)

if TYPE_CHECKING:
    import pyarrow as pa

DOWNWEIGHT_WARNING = 0.3
"""Warn when more than this fraction of a group's frames get w < LOW_TRUST."""


@dataclass
class CurationResult:
    """Per-frame outputs (in the caller's frame order) and per-group ribbons."""

    phase: np.ndarray
    bin: np.ndarray
    weight: np.ndarray
    target: np.ndarray
    residual: np.ndarray
    z: np.ndarray
    # the z of the repair's strength (not in the paper): after the repair's own running median
    # (--repair-detrend-window), before any detrending with --no-repair-detrend; z itself where the
    # repair's residual is the trust's
    repair_z: np.ndarray
    support: np.ndarray
    ribbons: dict[int, Ribbon]
    tangent: dict[int, str]
    action_frame: dict[int, str]  # group -> "absolute" or "delta" (--action-frame; not in the paper)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    phase_quality: dict[int, dict] = field(default_factory=dict)  # group -> phase-quality report (JSON-able)

    def ribbon_table(self) -> pa.Table:
        """All ribbons as one table, groups in order (the layout of ``meta/pacer/ribbon.parquet``)."""
        import pyarrow as pa

        return pa.concat_tables([r.to_table(g) for g, r in sorted(self.ribbons.items())])


def _validate(state: np.ndarray, action: np.ndarray, episode: np.ndarray, *others: np.ndarray | None) -> None:
    n = len(episode)
    if state.ndim != 2 or action.ndim != 2:
        raise ValueError(
            f"state and action must be 2-D (frames x dims); got {state.shape} and {action.shape}"
        )
    for name, arr in [("state", state), ("action", action)] + [("group/frame_index", o) for o in others]:
        if arr is not None and len(arr) != n:
            raise ValueError(
                f"{name} has {len(arr)} frames but episode_index has {n}; pass arrays of one length"
            )
    for name, arr in [("state", state), ("action", action)]:
        bad = ~np.isfinite(arr)
        if bad.any():
            frame = int(np.flatnonzero(bad.any(axis=1))[0])
            raise ValueError(
                f"{name} has NaN/inf values (first at frame {frame}); clean or drop those frames"
            )
    if n == 0:
        raise ValueError("no frames to curate")


class _LazyStats:
    """The phase-bin LOO statistics of ``work``, computed when first read (not in the paper).

    The default consensus (``anchor='state'``, ``align='nearest'``) forms its own anchors and never reads
    them, so at 1M frames it does not pay for one more exact LOO pass and its (N, d) anchor.
    """

    def __init__(self, compute: Callable[[], LooStats]) -> None:
        self._compute = compute
        self._stats: LooStats | None = None

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if self._stats is None:
            self._stats = self._compute()
        return getattr(self._stats, name)


def _curate_group(
    state: np.ndarray,
    action: np.ndarray,
    episode: np.ndarray,
    cfg: CurationConfig,
    seed: int,
    progress: bool,
    timings: dict[str, float],
    loo_fn: StatsFn = loo_statistics,
    jobs: int | None = None,
) -> dict:
    """Algorithm 1 for one task; frames sorted by (episode, frame)."""
    t0 = time.perf_counter()
    phase, phase_report = estimate_phase_report(state, episode, cfg.phase, seed, cfg.bins, progress, jobs)
    bin_index = assign_bins(phase, cfg.bins)
    t1 = time.perf_counter()

    # Pace-normalised residuals (not in the paper): work with the action per unit of phase, rescaled to the
    # typical rate, and map the repaired label back to the demo's own pace at the end.
    pace = None
    shown = action  # a / 1 is a: no copy without the pace
    if cfg.residual == "pace":
        rate = phase_rate(phase, episode, cyclic=phase_report["cyclic"])
        pace = rate / np.median(rate)
        shown = action / pace[:, None]
    speed = state_speed(state, episode)
    cyclic = phase_report["cyclic"]
    ribbon = compute_ribbon(state, shown, speed, bin_index, episode, cfg.bins, cyclic)
    # The action frame (not in the paper, frame.py): position targets are compared as u = a - x
    frame = choose_action_frame(state, action, cfg.action_frame)
    work, repair_ribbon = shown, ribbon
    if frame == "delta":
        work = action - state
        if pace is not None:
            work /= pace[:, None]
        if cfg.rho_0 > 0 or cfg.eta_0 > 0:  # steps 3-4 of the repair read the ribbon: the one of u
            repair_ribbon = compute_ribbon(state, work, speed, bin_index, episode, cfg.bins, cyclic)
    t2 = time.perf_counter()

    def phase_stats() -> LooStats:
        if cfg.leave_one_out:
            stats = loo_fn(work, bin_index, episode, cfg.bins)
        else:
            stats = pooled_statistics(work, bin_index, cfg.bins)
        if cfg.no_support == "widen":
            widen_support(work, bin_index, episode, stats)
        return stats

    if uses_consensus(cfg):  # (not in the paper) state-conditioned anchor, temporal pooling: consensus.py
        lazy = cast(LooStats, _LazyStats(phase_stats))
        con = curate_consensus(work, state, bin_index, episode, lazy, cfg, loo_fn, jobs)
        assert con.weight is not None  # curate_consensus always computes the trust
        loo_anchor, support, residual, z, weight = con.anchor, con.support, con.residual, con.z, con.weight
        repair_z = z if con.repair_z is None else con.repair_z
    else:
        stats = phase_stats()
        loo_anchor, support = stats.anchor, stats.support
        residual = np.zeros(len(work))
        for rows in row_blocks(*work.shape):  # ||a - alpha||, without (N, d) temporaries
            r = np.linalg.norm(work[rows] - np.nan_to_num(loo_anchor[rows]), axis=1)
            residual[rows] = np.where(support[rows] > 0, r, 0.0)
        z = robust_z(residual, stats.median_residual, stats.mad, cfg.eps, cfg.z_score)
        z = np.where(support > 0, z, 0.0)
        weight = consensus_weight(z, support, cfg.tukey_c, cfg.w_min)
        repair_z = z
    t3 = time.perf_counter()

    tangent = choose_tangent(state, action if frame == "absolute" else work, episode, cfg.tangent)
    # w_r of --repair-deadzone, --repair-tukey-c and --repair-detrend (not in the paper): the trust itself
    # when the repair's z, dead zone and cutoff are the trust's
    strength = weight
    if repair_z is not z or cfg.repair_deadzone != cfg.z_deadzone or cfg.repair_tukey_c != cfg.tukey_c:
        strength = consensus_weight(repair_z, support, cfg.repair_tukey_c, cfg.w_min, cfg.repair_deadzone)
    target = _repair(work, loo_anchor, support > 0, strength, repair_ribbon, bin_index, tangent, cfg)
    if pace is not None:
        np.multiply(target, pace[:, None], out=target)
    target = ema_smooth(target, weight, episode, cfg.kappa, copy=False)
    if frame == "delta":  # back to the recorded frame: y* = u* + x
        np.add(target, state, out=target)
    t4 = time.perf_counter()
    for stage, dt in [("phase", t1 - t0), ("ribbon", t2 - t1), ("trust", t3 - t2), ("repair", t4 - t3)]:
        timings[stage] = timings.get(stage, 0.0) + dt
    return dict(
        phase=phase,
        bin=bin_index,
        weight=weight,
        target=target,
        residual=residual,
        z=z,
        repair_z=repair_z,
        support=support,
        ribbon=ribbon,
        tangent=tangent,
        action_frame=frame,
        phase_quality=phase_report,
    )


def _repair(
    work: np.ndarray,
    loo_anchor: np.ndarray,
    supported: np.ndarray,
    weight: np.ndarray,
    ribbon: Ribbon,
    bin_index: np.ndarray,
    tangent: str,
    cfg: CurationConfig,
) -> np.ndarray:
    """Steps 1-4 of Sec. 3.5 in blocks of frames: the per-bin direction and speed are gathered per block,
    and the anchor falls back to the label where no other demo reaches the bin (the label is kept)."""
    table = ribbon.t_s if tangent == "state" else ribbon.t_a
    beta = np.nan_to_num(ribbon.beta_a)
    target = np.empty(work.shape)
    for rows in row_blocks(*work.shape):
        b = bin_index[rows]
        pseudo_labels(
            work[rows],
            np.where(supported[rows, None], loo_anchor[rows], work[rows]),
            weight[rows],
            table[b],
            beta[b],
            lambda_debias=cfg.lambda_debias,
            rho_0=cfg.rho_0,
            eta_0=cfg.eta_0,
            state_tangent=tangent == "state",
            out=target[rows],
        )
    return target


def curate(
    state: np.ndarray,
    action: np.ndarray,
    episode_index: np.ndarray,
    config: CurationConfig | None = None,
    *,
    group: np.ndarray | None = None,
    frame_index: np.ndarray | None = None,
    progress: bool = False,
    loo_statistics: StatsFn | None = None,
    jobs: int | None = None,
) -> CurationResult:
    """Run PACER curation (Algorithm 1 without the final BC fit) on per-frame arrays.

    Args:
        state: (N, d_x) states x; action: (N, d_a) actions a; episode_index: (N,) demo id of each frame.
        config: hyperparameters (paper defaults).
        group: (N,) task id; each task gets its own phase and consensus. None pools all frames (group -1).
        frame_index: (N,) time index within the demo; frames may come in any order (default: given order).
        progress: show progress bars.
        loo_statistics: the exact LOO statistics of Sec. 3.4 (default: :func:`trust.loo_statistics`);
            :func:`pacer_curate.ray_engine.curate_ray` passes a distributed one with the same result.
        jobs: cores for the stages that split across them (processes for the aligned consensus of
            ``align='nearest'``, up to 2 threads for the learned phase); None: every usable core, 1: this
            process alone, one thread. The result is the same.

    Returns:
        A :class:`CurationResult` with per-frame phase, bin, weight, target, residual, z and support, in the
        order of the inputs, and one ribbon per group.

    Raises:
        ValueError: on malformed input (one line naming the problem and the fix).
    """
    cfg = config or CurationConfig()
    state = np.asarray(state, dtype=np.float64)
    action = np.asarray(action, dtype=np.float64)
    if state.ndim == 1:
        state = state[:, None]
    if action.ndim == 1:
        action = action[:, None]
    episode = np.asarray(episode_index).astype(np.int64)
    _validate(state, action, episode, group, frame_index)
    groups = (
        np.full(len(episode), -1, dtype=np.int64) if group is None else np.asarray(group).astype(np.int64)
    )
    frames = np.arange(len(episode)) if frame_index is None else np.asarray(frame_index)
    order = np.lexsort((frames, episode))
    if np.any(groups[order][1:] != groups[order][:-1]) and np.any(
        (episode[order][1:] == episode[order][:-1]) & (groups[order][1:] != groups[order][:-1])
    ):
        raise ValueError("an episode spans several tasks; give each episode a single task (group) index")

    n, d_a = action.shape
    floats = ("phase", "weight", "residual", "z", "repair_z", "target")
    kinds: dict[str, type] = {k: np.float64 for k in floats}
    kinds.update(bin=np.int64, support=np.int64)
    out: dict[str, np.ndarray] = {}
    ribbons: dict[int, Ribbon] = {}
    tangents: dict[int, str] = {}
    frames_of: dict[int, str] = {}
    timings: dict[str, float] = {}
    warnings: list[str] = []
    phase_quality: dict[int, dict] = {}
    for g in np.unique(groups):
        rows = order[groups[order] == g]
        # one task in frame order (the usual case): views, and the group's outputs are the results
        whole = rows.size == n and bool(np.all(rows == np.arange(n)))
        n_demos = np.unique(episode[rows]).size
        label = "the dataset" if g == -1 else f"task {g}"
        if n_demos < 2:
            hint = "" if g == -1 else " (or pool tasks)"
            raise ValueError(
                f"{label} has only {n_demos} demonstration; leave-one-out consensus needs >= 2{hint}"
            )
        select = slice(None) if whole else rows
        res = _curate_group(
            state[select],
            action[select],
            episode[select],
            cfg,
            cfg.seed + max(int(g), 0),
            progress,
            timings,
            loo_fn=loo_statistics or trust.loo_statistics,
            jobs=jobs,
        )
        if whole:
            out = {key: np.asarray(res[key], dtype=kind) for key, kind in kinds.items()}
        else:
            if not out:
                out = {
                    key: np.zeros((n, d_a) if key == "target" else n, dtype=kind)
                    for key, kind in kinds.items()
                }
            for key in out:
                out[key][rows] = res[key]
        ribbons[int(g)], tangents[int(g)] = res["ribbon"], res["tangent"]
        frames_of[int(g)] = res["action_frame"]
        phase_quality[int(g)] = res["phase_quality"]
        if res["phase_quality"]["warning"]:
            warnings.append(f"{label}: {res['phase_quality']['warning']}")
        low = float(np.mean(res["weight"] < LOW_TRUST))
        if low > DOWNWEIGHT_WARNING:
            hint = (
                " try z_score='centred'" if cfg.z_score == "paper" else " check the phase and the bin count"
            )
            warnings.append(
                f"{label}: {low:.0%} of frames have trust w < {LOW_TRUST}, more than local slip-ups "
                f"explain;{hint}"
            )
    return CurationResult(
        ribbons=ribbons,
        tangent=tangents,
        action_frame=frames_of,
        timings=timings,
        warnings=warnings,
        phase_quality=phase_quality,
        **out,
    )
