"""How well a phase synchronises the demos: measured and reported for every run (not in the paper).

Everything downstream (bins, consensus, trust, repair; paper Sec. 3.3-3.5) assumes that tau puts the same
stage of the task in the same bin. Sec. 3.2 *asks* for monotonicity, g(x_t) > g(x_t') for t > t', but a
state-only score cannot deliver it when demos revisit states (return home, closed loops, periodic gaits), and
one global min-max squeezes demos that start from per-demo offsets. This module measures that, torch-free:

- per-episode Kendall tau of the phase against the frame index (Sec. 3.2's requirement, as a rank statistic),
- per-episode phase range, bin span and bin coverage (Sec. 3.3's bins),
- frames without leave-one-out support: in a bin no other demo reaches (Sec. 3.4's I_b^(-i) is empty),
- properties of the *state* that explain a failure: a seam (demos end where they start), revisited states
  (close in state, far apart in time), and a dominant oscillation (periodic state),

and condenses them into a ``verdict`` and a one-line warning naming the problem and the option that fixes it.
All functions take frames sorted by (episode, frame), each episode one contiguous run.
"""

from __future__ import annotations

import numpy as np

from pacer_curate.stats import episode_runs

MAX_TAU_FRAMES = 600
"""Kendall tau is computed on at most this many evenly spaced frames per episode (O(T^2) pairs)."""
REVISIT_SAMPLES = 128
"""The revisit detector compares this many evenly spaced frames of every episode (all episodes at once)."""

SEAM_RATIO = 0.2
"""A demo has a seam when ||x_end - x_start|| < SEAM_RATIO * max_t ||x_t - x_start|| (standardised x)."""
REVISIT_GAP, REVISIT_RADIUS, REVISIT_FRACTION = 0.25, 0.1, 0.3
"""A frame is revisited when a frame at least REVISIT_GAP of the demo away in time is within REVISIT_RADIUS
of the demo's excursion in state; the state revisits when the median demo has REVISIT_FRACTION such frames."""
PERIODIC_TURNS, PERIODIC_TAU = 1.5, 0.8
"""The state is periodic when its dominant oscillation turns at least PERIODIC_TURNS cycles per demo
(median), steadily: median Kendall tau of the unwrapped angle against time >= PERIODIC_TAU."""
LOW_TAU_SHARE, NET_PROGRESS = 0.2, 0.8
"""Non-monotone also when more than LOW_TAU_SHARE of the episodes have tau below the threshold, or when the
median episode's net progress (end phase - start phase) / (max - min) is below NET_PROGRESS: the phase
falls back at the end, as a state-only phase does where demos end in their start state."""
START_SPREAD, NARROW_SHARE, ALIGNED_START = 0.2, 0.25, 0.1
"""Compressed: the median episode spans fewer bins than the threshold, unless the demos all start near 0
(median start and 10th-90th percentile spread of the start phases at most ALIGNED_START: partial progress of
demos that stop early, which the global min-max keeps on purpose); or the start phases spread over more than
START_SPREAD and more than NARROW_SHARE of the episodes span fewer bins than the threshold."""
UNSUPPORTED_SHARE = 0.1
"""Verdict ``unsupported`` when more than this share of frames has no leave-one-out support."""

FIELDS = {
    "method": "the phase method used (after --phase-method auto chose one)",
    "verdict": "ok | non-monotone | periodic | compressed | unsupported: the first problem found",
    "warning": "one line naming the problem and the option that fixes it (null when the verdict is ok)",
    "kendall_tau": "per episode: Kendall tau-b of the phase against the frame index (1 = monotone); for the "
    "cyclic phase, of the unwrapped cycle count",
    "net_progress_median": "median over episodes of (end phase - start phase) / (max - min); 1 = ends on top",
    "phase_range": "per episode: max - min of the phase",
    "bin_span": "per episode: share of the B bins between its first and last bin (cyclic: bins visited)",
    "bin_coverage": "per episode: share of min(B, frames) bins it visits",
    "frac_without_support": "share of frames in a bin that no other demo reaches (no leave-one-out evidence)",
    "seam": "demos end close to where they start (median ||x_end - x_start|| / excursion below the limit)",
    "revisits": "states far apart in time are close in state (return home, loops): median share of frames",
    "periodic": "the state's dominant oscillation turns steadily: median cycles per demo",
}
"""What each entry of the report means (copied into the report as ``fields``)."""


def standardise(state: np.ndarray) -> np.ndarray:
    """States z-scored per dimension over all frames, as the learned phase sees them (Sec. 3.2 input)."""
    x = np.asarray(state, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    z = x - x.mean(axis=0)
    std = np.sqrt(np.square(z).sum(axis=0) / max(len(z), 1))  # x.std(axis=0)'s floats, one temporary less
    z /= np.where(std > 1e-12, std, 1.0)
    return z


def kendall_tau(values: np.ndarray, episode: np.ndarray, max_frames: int = MAX_TAU_FRAMES) -> np.ndarray:
    """Per-episode Kendall tau-b of ``values`` against the frame order (NaN for episodes under 2 frames).

    Time has no ties, so tau_b = sum_{t < t'} sign(v_t' - v_t) / sqrt(n0 (n0 - n_ties)) with n0 = n(n-1)/2.
    Episodes longer than ``max_frames`` use evenly spaced frames. A constant episode gets 0. (Not in the
    paper: it measures Sec. 3.2's monotonicity requirement.)

    The sum is n0 - n_ties - 2 n_inversions, exact integers counted for all episodes of one sampled length
    at once (:func:`_pair_counts`, O(n log n) per episode), so the floats are those of the pair-by-pair sum.
    """
    starts, lengths = episode_runs(episode)
    tau = np.full(len(starts), np.nan)
    sampled = np.minimum(lengths, max_frames)
    for n in np.unique(sampled[sampled >= 2]):  # a loop over sampled lengths, not over demos
        ids = np.flatnonzero(sampled == n)
        idx = np.linspace(0, lengths[ids] - 1, n, axis=1).round().astype(np.int64)
        v = np.asarray(values[starts[ids, None] + idx], dtype=np.float64)
        exact = np.isfinite(v).all(axis=1) & (idx[:, 1:] != idx[:, :-1]).all(axis=1)
        for k in ids[~exact]:  # NaN (or repeated samples): pair by pair, as written above
            tau[k] = _kendall_one(values, starts[k], lengths[k], max_frames)
        ids, v = ids[exact], v[exact]
        if not ids.size:
            continue
        n0 = int(n) * (int(n) - 1) // 2
        ties, inversions = _pair_counts(v)
        s = (n0 - ties - 2 * inversions).astype(np.float64)
        some = ties < n0
        tau[ids] = np.where(some, s / np.sqrt(np.where(some, n0 * (n0 - ties), 1)), 0.0)
    return tau


def _pair_counts(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of (rows, n) finite ``v``: pairs t < t' with v_t = v_t' (ties) and with v_t > v_t'
    (inversions), exactly, by a bottom-up merge count vectorised over rows (log2 n levels)."""
    rows, n = v.shape
    order = np.argsort(v, axis=1, kind="stable")
    ordered = np.take_along_axis(v, order, axis=1)
    new = np.ones((rows, n), dtype=bool)
    new[:, 1:] = ordered[:, 1:] != ordered[:, :-1]
    rank = np.empty((rows, n), dtype=np.int64)  # dense rank of each value within its row
    np.put_along_axis(rank, order, np.cumsum(new, axis=1) - 1, axis=1)
    counts = np.bincount((np.arange(rows)[:, None] * n + rank).ravel(), minlength=rows * n)
    ties = (counts * (counts - 1) // 2).reshape(rows, n).sum(axis=1)
    inversions = np.zeros(rows, dtype=np.int64)
    position = np.arange(n)
    width = 1
    while width < n:  # pairs split between the left and right half of a block of 2 * width positions
        block, left = position // (2 * width), position % (2 * width) < width
        blocks = int(block[-1]) + 1
        key = (np.arange(rows)[:, None] * blocks + block[None, :]) * n + rank  # (row, block, rank)
        lefts = np.sort(key[:, left].ravel())
        right = key[:, ~left].ravel()
        top = (right // n) * n + (n - 1)  # the largest key of the right value's (row, block)
        above = np.searchsorted(lefts, top, side="right") - np.searchsorted(lefts, right, side="right")
        inversions += above.reshape(rows, -1).sum(axis=1)
        width *= 2
    return ties, inversions


def _kendall_one(values: np.ndarray, s: int, n: int, max_frames: int) -> float:
    """Kendall tau-b of one episode (frames s .. s + n - 1), sign by sign."""
    idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(np.int64))
    v = np.asarray(values[s + idx], dtype=np.float64)
    sign = np.sign(v[None, :] - v[:, None])
    upper = np.triu(np.ones_like(sign, dtype=bool), 1)
    n0 = upper.sum()
    ties = np.count_nonzero((sign == 0) & upper)
    return float(sign[upper].sum() / np.sqrt(n0 * (n0 - ties))) if ties < n0 else 0.0


def unwrap_turns(angle: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """Unwrap an angle (radians) within each demo and return it in cycles (turns), vectorised."""
    starts, lengths = episode_runs(episode)
    step = np.diff(angle, prepend=angle[:1])
    step = np.mod(step + np.pi, 2 * np.pi) - np.pi
    step[starts] = 0.0
    cum = np.cumsum(step)
    unwrapped = angle[np.repeat(starts, lengths)] + cum - np.repeat(cum[starts], lengths)
    return unwrapped / (2 * np.pi)


def oscillation_turns(z: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """The dominant oscillation of the standardised state as an unwrapped angle, in turns, per frame.

    The angle of the first two principal components, each scaled to unit variance (so that an elliptic
    orbit turns at a uniform rate); when the state has one dominant direction only (a second eigenvalue
    under 5% of the first), the angle of (PC1, d PC1 / dt) instead, the phase portrait of an oscillator.
    The direction is chosen so that the median demo turns forward; the same state always gets the same
    angle, so demos are compared on one circle. (Not in the paper.)
    """
    z = z - z.mean(axis=0)
    cov = z.T @ z / max(len(z), 1)
    eigval, eigvec = np.linalg.eigh(cov)
    order = np.argsort(eigval)[::-1]
    eigval, eigvec = eigval[order], eigvec[:, order]
    columns = np.arange(eigvec.shape[1])
    eigvec = eigvec * np.sign(eigvec[np.argmax(np.abs(eigvec), axis=0), columns] + 1e-300)  # a fixed sign
    pc1 = z @ eigvec[:, 0]
    if eigvec.shape[1] >= 2 and eigval[1] >= 0.05 * max(eigval[0], 1e-300):
        pc2 = z @ eigvec[:, 1]
    else:
        starts, lengths = episode_runs(episode)
        pc2 = np.zeros_like(pc1)
        for s, n in zip(starts, lengths, strict=True):  # a loop over demos, not frames
            if n >= 2:
                pc2[s : s + n] = np.gradient(pc1[s : s + n])
    scale1, scale2 = pc1.std(), pc2.std()
    angle = np.arctan2(pc2 / (scale2 if scale2 > 0 else 1.0), pc1 / (scale1 if scale1 > 0 else 1.0))
    turns = unwrap_turns(angle, episode)
    starts, lengths = episode_runs(episode)
    net = turns[starts + lengths - 1] - turns[starts]
    if np.median(net) < 0:
        turns = unwrap_turns(-angle, episode)
    return turns


GEOMETRY_ELEMENTS = 4_000_000
"""Values (frames x d) of the distances to the demo's start formed at once in :func:`state_geometry`."""


def _demo_blocks(lengths: np.ndarray, d: int, elements: int) -> list[slice]:
    """Consecutive runs of whole demos of at most ``elements`` values (d per frame; one demo at least)."""
    blocks, lo, size = [], 0, 0
    for k, n in enumerate(lengths):
        if size and size + n * d > elements:
            blocks.append(slice(lo, k))
            lo, size = k, 0
        size += n * d
    if len(lengths):
        blocks.append(slice(lo, len(lengths)))
    return blocks


def state_geometry(state: np.ndarray, episode: np.ndarray) -> dict:
    """Seam, revisit and periodicity measurements of the state alone (independent of any phase).

    Returns per-episode arrays ``seam_ratio`` (||x_end - x_start|| / max_t ||x_t - x_start|| on standardised
    x, each end the mean of 2% of the demo), ``revisit_fraction`` (on ``REVISIT_SAMPLES`` evenly spaced
    frames per demo, all demos at once), ``turns`` (net cycles of the dominant oscillation), ``turn_tau``
    (Kendall tau of its unwrapped angle) and the per-frame ``oscillation`` in turns. Demos under 3 frames
    get no seam (ratio 1) and no revisits. (Not in the paper.)
    """
    z = standardise(state)
    starts, lengths = episode_runs(episode)
    ends = starts + lengths
    cum = np.empty((len(z) + 1, z.shape[1]))
    cum[0] = 0.0
    np.cumsum(z, axis=0, out=cum[1:])  # the floats of np.vstack([0, cumsum]) without its second copy
    edge = np.maximum(1, np.round(0.02 * lengths).astype(np.int64))
    first = (cum[starts + edge] - cum[starts]) / edge[:, None]
    last = (cum[ends] - cum[ends - edge]) / edge[:, None]
    del cum  # (N, d): the largest array here besides z
    excursion = np.empty(len(starts))
    for block in _demo_blocks(
        lengths, z.shape[1], GEOMETRY_ELEMENTS
    ):  # bounds the (frames, d) distances to the start
        rows = slice(starts[block.start], ends[block.stop - 1])
        far = np.linalg.norm(z[rows] - np.repeat(first[block], lengths[block], axis=0), axis=1)
        excursion[block] = np.maximum.reduceat(far, starts[block] - starts[block.start])
    valid = (lengths >= 3) & (excursion > 1e-12)
    seam = np.where(valid, np.linalg.norm(last - first, axis=1) / np.where(valid, excursion, 1.0), 1.0)

    u = np.linspace(0.0, 1.0, REVISIT_SAMPLES)
    far_in_time = np.abs(u[:, None] - u[None, :]) >= REVISIT_GAP
    revisited = np.zeros(len(starts))
    for c in range(0, len(starts), 256):  # blocks of demos bound the (demos, samples, samples) distances
        block = slice(c, c + 256)
        rows = starts[block, None] + np.round(u[None, :] * (lengths[block, None] - 1)).astype(np.int64)
        x = z[rows]  # (demos, samples, d)
        sq = np.sum(x**2, axis=2)
        dist2 = sq[:, :, None] + sq[:, None, :] - 2.0 * np.einsum("bid,bjd->bij", x, x)
        close = (dist2 < (REVISIT_RADIUS * excursion[block])[:, None, None] ** 2) & far_in_time
        revisited[block] = close.any(axis=2).mean(axis=1)
    revisit = np.where(valid, revisited, 0.0)

    turns = oscillation_turns(z, episode)
    net = turns[ends - 1] - turns[starts]
    return dict(
        seam_ratio=seam,
        revisit_fraction=revisit,
        turns=net,
        turn_tau=kendall_tau(turns, episode),
        oscillation=turns,
    )


def without_support(bin_index: np.ndarray, episode: np.ndarray, bins: int) -> np.ndarray:
    """Per frame: True when no other demo has a frame in its bin (I_b^(-i) empty, Sec. 3.4)."""
    _, demo = np.unique(episode, return_inverse=True)
    pairs = np.unique(demo.astype(np.int64) * bins + bin_index)
    demos_per_bin = np.bincount(pairs % bins, minlength=bins)
    return demos_per_bin[bin_index] < 2


def _median(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else None


def _per_episode(ids: np.ndarray, values: np.ndarray, digits: int = 4) -> dict[str, float | None]:
    return {
        str(int(e)): (round(float(v), digits) if np.isfinite(v) else None)
        for e, v in zip(ids, values, strict=True)
    }


def phase_quality(
    phase: np.ndarray,
    episode: np.ndarray,
    bins: int,
    geometry: dict,
    *,
    method: str,
    cyclic: bool = False,
    turns: np.ndarray | None = None,
    min_tau: float = 0.9,
    min_span: float = 0.8,
) -> dict:
    """The phase-quality report of one group: a JSON-serialisable dict (see :data:`FIELDS`).

    Args:
        phase: (N,) tau in [0, 1] (a cycle fraction in [0, 1) when ``cyclic``); episode: (N,) sorted ids.
        bins: B of Sec. 3.3. geometry: :func:`state_geometry` of the same frames.
        method: the phase method that produced ``phase`` (recorded as ``method``).
        turns: for a cyclic phase, the unwrapped phase in cycles (Kendall tau is taken of it).
        min_tau: median per-episode Kendall tau a phase needs to count as monotone.
        min_span: share of the bins an episode must span to count as spread.
    (Not in the paper.)
    """
    phase = np.asarray(phase, dtype=np.float64)
    starts, lengths = episode_runs(episode)
    ends = starts + lengths - 1
    ids = episode[starts]
    tau = kendall_tau(turns if (cyclic and turns is not None) else phase, episode)
    lo = np.minimum.reduceat(phase, starts)
    hi = np.maximum.reduceat(phase, starts)
    bin_index = np.minimum((phase * bins).astype(np.int64), bins - 1)
    _, demo = np.unique(episode, return_inverse=True)
    visited = np.bincount(np.unique(demo.astype(np.int64) * bins + bin_index) // bins, minlength=len(starts))
    coverage = visited / np.minimum(bins, lengths)
    if cyclic:
        span = visited / bins
    else:
        span = (
            np.minimum((hi * bins).astype(np.int64), bins - 1)
            - np.minimum((lo * bins).astype(np.int64), bins - 1)
            + 1
        ) / bins
    alone = without_support(bin_index, episode, bins)

    seam_ratio, revisit, net_turns = geometry["seam_ratio"], geometry["revisit_fraction"], geometry["turns"]
    seam = bool(np.median(seam_ratio) < SEAM_RATIO)
    revisits = bool(np.median(revisit) >= REVISIT_FRACTION)
    turn_tau = _median(geometry["turn_tau"])
    periodic = bool(np.median(np.abs(net_turns)) >= PERIODIC_TURNS and (turn_tau or 0.0) >= PERIODIC_TAU)

    finite_tau = tau[np.isfinite(tau)]
    tau_med = float(np.median(finite_tau)) if finite_tau.size else None
    low_share = float(np.mean(finite_tau < min_tau)) if finite_tau.size else 0.0
    net = np.where(lengths >= 2, (phase[ends] - phase[starts]) / np.maximum(hi - lo, 1e-12), 1.0)
    net_median = float(np.median(net))
    start_phase, end_phase = phase[starts], phase[ends]
    start_spread = float(np.quantile(start_phase, 0.9) - np.quantile(start_phase, 0.1))
    narrow_share = float(np.mean(span < min_span))
    partial_progress = bool(np.median(start_phase) <= ALIGNED_START and start_spread <= ALIGNED_START)
    frac_alone = float(alone.mean())

    problems: list[str] = []
    falls_back = not cyclic and net_median < NET_PROGRESS
    if tau_med is not None and (tau_med < min_tau or low_share > LOW_TAU_SHARE or falls_back):
        problems.append("periodic" if periodic and not cyclic else "non-monotone")
    if cyclic:
        if narrow_share > NARROW_SHARE:  # demos that do not go round the circle: not a periodic task
            problems.append("compressed")
    elif (np.median(span) < min_span and not partial_progress) or (
        start_spread > START_SPREAD and narrow_share > NARROW_SHARE
    ):
        problems.append("compressed")
    if frac_alone > UNSUPPORTED_SHARE:
        problems.append("unsupported")
    verdict = problems[0] if problems else "ok"

    report = {
        "method": method,
        "verdict": verdict,
        "problems": problems,
        "warning": None,
        "bins": int(bins),
        "episodes": len(starts),
        "kendall_tau": _per_episode(ids, tau),
        "kendall_tau_median": None if tau_med is None else round(tau_med, 4),
        "kendall_tau_min": None if not finite_tau.size else round(float(finite_tau.min()), 4),
        "share_tau_below_threshold": round(low_share, 4),
        "net_progress_median": round(net_median, 4),
        "phase_range": _per_episode(ids, hi - lo),
        "bin_span": _per_episode(ids, span),
        "bin_span_median": round(float(np.median(span)), 4),
        "bin_span_min": round(float(span.min()), 4),
        "bin_coverage": _per_episode(ids, coverage),
        "start_phase_median": round(float(np.median(start_phase)), 4),
        "end_phase_median": round(float(np.median(end_phase)), 4),
        "start_phase_spread": round(start_spread, 4),
        "frames_without_support": int(alone.sum()),
        "frac_without_support": round(frac_alone, 4),
        "seam": {
            "detected": seam,
            "ratio_median": round(float(np.median(seam_ratio)), 4),
            "limit": SEAM_RATIO,
        },
        "revisits": {
            "detected": revisits,
            "fraction_median": round(float(np.median(revisit)), 4),
            "limit": REVISIT_FRACTION,
        },
        "periodic": {
            "detected": periodic,
            "cycles_median": round(float(np.median(np.abs(net_turns))), 3),
            "steadiness_tau": None if turn_tau is None else round(turn_tau, 4),
            "limit": PERIODIC_TURNS,
        },
        "thresholds": {"min_tau": min_tau, "min_span": min_span},
        "fields": FIELDS,
    }
    report["warning"] = warning_line(report)
    return report


def warning_line(report: dict) -> str | None:
    """One line naming the phase's first problem and the option that fixes it (None when ``ok``)."""
    verdict = report["verdict"]
    if verdict == "ok":
        return None
    tau = report["kendall_tau_median"]
    if verdict in ("non-monotone", "periodic"):
        what = (
            f"median Kendall tau {tau:.2f} against time" if tau is not None else "the phase is not monotone"
        )
        if report["net_progress_median"] < NET_PROGRESS and report["method"] != "cyclic":
            what += f", demos end at {report['net_progress_median']:.0%} of their phase range"
        if report["periodic"]["detected"] and report["method"] != "cyclic":
            cycles = report["periodic"]["cycles_median"]
            return (
                f"phase: {what} and the state is periodic ({cycles:.1f} cycles per demo); "
                "use --phase-method cyclic"
            )
        if report["method"] == "cyclic":
            return f"phase: {what} (unwrapped): no steady oscillation; use --phase-method aligned"
        cause = []
        if report["seam"]["detected"]:
            cause.append("demos return to their start state (a seam)")
        if report["revisits"]["detected"]:
            cause.append(f"{report['revisits']['fraction_median']:.0%} of states are revisited")
        because = f"; {', '.join(cause)}" if cause else ""
        fix = "aligned" if report["method"] != "aligned" else "time"
        return f"phase: {what}{because}; use --phase-method {fix}"
    revisiting = report["seam"]["detected"] or report["revisits"]["detected"]
    if verdict == "compressed" and report["method"] == "cyclic":
        return (
            f"phase: compressed: the narrowest demo visits {report['bin_span_min']:.0%} of the circle "
            f"(median {report['periodic']['cycles_median']:.1f} cycles per demo): not periodic; use "
            "--phase-method aligned"
        )
    if verdict == "compressed" and revisiting and report["method"] == "learned":
        return (
            f"phase: compressed (the narrowest demo spans {report['bin_span_min']:.0%} of the bins, median "
            f"end phase {report['end_phase_median']:.2f}) and demos revisit states"
            f"{' (a seam)' if report['seam']['detected'] else ''}; use --phase-method aligned"
        )
    if verdict == "compressed":
        return (
            f"phase: compressed: the median demo spans {report['bin_span_median']:.0%} of the bins (the "
            f"narrowest {report['bin_span_min']:.0%}) and start phases spread over "
            f"{report['start_phase_spread']:.2f}; use --phase-normalise per_demo (or --phase-method auto)"
        )
    return (
        f"phase: {report['frac_without_support']:.0%} of frames lie in bins no other demo reaches (no "
        "leave-one-out evidence); use --phase-normalise per_demo or --no-support-bins widen"
    )
