"""Stage 1: a task phase tau in [0, 1] (paper Sec. 3.2, Algorithm 1 PHASEESTIMATE) and its quality report.

Methods (``PhaseConfig.method``):

- ``learned``: the paper's state-only ranking phase (Sec. 3.2), normalised ``global``, ``per_demo`` or
  ``quantile``;
- ``time``: the normalised frame index;
- ``aligned`` (not in the paper): every demo aligned to a reference demo by dynamic time warping on the
  standardised state; the phase of a frame is the consensus normalised time of the reference frames it is
  matched to. Monotone by construction, so a return home or a closed loop keeps a comparable phase;
- ``cyclic`` (not in the paper): the cycle fraction of the state's dominant oscillation, for periodic tasks;
- ``auto`` (not in the paper): the learned phase when its quality report says it is monotone and spread,
  else a renormalisation of the same scores, the cyclic phase for a periodic state, or the aligned phase.

The phase is only a synchronisation coordinate for curation and never reaches the policy, so the methods
that are not in the paper may use the frame order. All functions take frames sorted by (episode, frame) so
that each episode is one contiguous run. See docs/phase.md.
"""

from __future__ import annotations

import numpy as np

from pacer_curate.config import PhaseConfig, PhaseNorm
from pacer_curate.phase_quality import oscillation_turns, phase_quality, standardise, state_geometry
from pacer_curate.stats import episode_runs

DTW_CHUNK_ELEMENTS = 4_000_000
"""Cost entries (demos x frames x reference frames) aligned at once: bounds the aligned phase's memory."""
EARLY_STOP_EVERY, EARLY_STOP_PAIRS = 25, 4096
"""With --phase-early-stop: check the held-out pair loss every this many Adam steps, on this many pairs."""
SCORE_ROWS = 8192
"""Frames scored per forward pass of g_psi: 2-3x faster than one batch and without the (N, hidden)
activations of all frames at once (1M x 64 float32 = 256 MB per layer). The same floats as one batch as
long as it is a multiple of the matmul kernels' row tile (a row's float depends on whether it falls in a
full tile or the remainder: a block size of 257 changes the last bit of some rows), hence a power of 2."""


def time_phase(episode: np.ndarray, horizon: int | None = None) -> np.ndarray:
    """Normalised frame index of every frame: t / (T_i - 1) per demo (0 for a one-frame demo), or
    min(t / (horizon - 1), 1) with a common ``horizon``, which leaves early-stopping demos below 1."""
    starts, lengths = episode_runs(episode)
    position = np.arange(episode.size) - np.repeat(starts, lengths)
    if horizon is not None:
        return np.minimum(position / max(horizon - 1, 1), 1.0)
    return position / np.maximum(np.repeat(lengths, lengths) - 1, 1)


def normalise_scores(
    score: np.ndarray, episode: np.ndarray, how: PhaseNorm, quantile: float = 0.01
) -> np.ndarray:
    """Map scores g_psi(x) to [0, 1]: one min-max over all frames (``global``), per demo (``per_demo``), or
    between the ``quantile`` and 1 - ``quantile`` quantiles of all frames, clipped (``quantile``).

    ``global`` keeps partial progress: a demo that stops early ends below 1. ``quantile`` (not in the paper)
    keeps it too but is not stretched by a few outlying frames. A constant score maps to 0.
    """
    if how == "global":
        lo, hi = score.min(), score.max()
        return (score - lo) / (hi - lo) if hi > lo else np.zeros_like(score)
    if how == "quantile":
        lo, hi = np.quantile(score, [quantile, 1.0 - quantile])
        return np.clip((score - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(score)
    starts, lengths = episode_runs(episode)
    lo = np.repeat(np.minimum.reduceat(score, starts), lengths)
    hi = np.repeat(np.maximum.reduceat(score, starts), lengths)
    span = hi - lo
    return np.where(span > 0, (score - lo) / np.where(span > 0, span, 1.0), 0.0)


def sample_pairs(
    episode: np.ndarray, n_pairs: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``n_pairs`` frame pairs (earlier, later) from the same demo, uniformly over frames.

    The first frame is drawn uniformly among frames of demos with >= 2 frames, the second uniformly among
    the *other* frames of its demo; the pair is then ordered in time. Every within-demo pair (t, t') is thus
    equally likely for a given demo, and demos are weighted by length, as in the full sum of Sec. 3.2.
    """
    starts, lengths = episode_runs(episode)
    eligible = lengths >= 2
    if not eligible.any():
        raise ValueError("the learned phase needs a demo with at least 2 frames; use phase method 'time'")
    starts, lengths = starts[eligible], lengths[eligible]
    cum = np.cumsum(lengths)
    first = rng.integers(0, cum[-1], n_pairs)
    demo = np.searchsorted(cum, first, side="right")
    pos1 = first - (cum[demo] - lengths[demo])
    pos2 = rng.integers(0, lengths[demo] - 1)
    pos2 = pos2 + (pos2 >= pos1)
    early, late = np.minimum(pos1, pos2), np.maximum(pos1, pos2)
    return starts[demo] + early, starts[demo] + late


def ranking_scores(
    state: np.ndarray, episode: np.ndarray, config: PhaseConfig, seed: int, progress: bool = False
) -> np.ndarray:
    """Train the scorer g_psi with the pairwise logistic ranking loss and return g_psi(x) of every frame.

    L_rank = mean over sampled pairs t > t' of log(1 + exp(m - (g(x_t) - g(x_t')))) (Sec. 3.2), on states
    standardised per dimension; Adam; everything seeded. With ``config.early_stop`` > 0 (not in the paper)
    training stops once the 0-1 loss on held-out pairs (the share ranked against time; the pairs are drawn
    after the training pairs, so these are unchanged) falls by less than ``early_stop`` over
    ``EARLY_STOP_EVERY`` steps: the steps run are then a prefix of the full run. (The logistic loss itself
    keeps falling as g_psi grows, so it is no stopping signal.)
    """
    import torch  # lazy: only the learned phase needs torch
    from tqdm.auto import tqdm

    x = np.asarray(state, dtype=np.float32)
    mean, std = x.mean(axis=0), x.std(axis=0)
    x = (x - mean) / np.where(std > 1e-12, std, 1.0)
    rng = np.random.default_rng(seed)
    early, late = sample_pairs(episode, config.steps * config.pairs_per_step, rng)
    held = sample_pairs(episode, EARLY_STOP_PAIRS, rng) if config.early_stop > 0 else None

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        scorer = torch.nn.Sequential(
            torch.nn.Linear(x.shape[1], config.hidden),
            torch.nn.SiLU(),
            torch.nn.Linear(config.hidden, config.hidden),
            torch.nn.SiLU(),
            torch.nn.Linear(config.hidden, 1),
        )
    adam = _Adam(list(scorer.parameters()), lr=config.lr)
    xt = torch.from_numpy(x)
    e_all = torch.from_numpy(early).view(config.steps, -1)
    l_all = torch.from_numpy(late).view(config.steps, -1)
    if held is not None:
        held_rows = torch.from_numpy(np.concatenate([held[1], held[0]]))
    previous = np.inf
    threads, flushing = torch.get_num_threads(), _flushes_subnormals(torch)
    try:
        # a tiny MLP: threads only add overhead, and results stay thread-count independent
        torch.set_num_threads(1)
        # Well-ranked pairs put softplus deep in its tail, whose gradients are subnormal floats, ~3x slower
        # on a CPU. Flushing them to zero changes no weight (a subnormal step is ~1e-33 of a weight).
        torch.set_flush_denormal(True)
        for step in tqdm(range(config.steps), desc="phase (ranking loss)", disable=not progress, leave=False):
            g = scorer(xt[torch.cat([l_all[step], e_all[step]])]).squeeze(-1)
            g_late, g_early = g.chunk(2)
            loss = torch.nn.functional.softplus(config.margin - (g_late - g_early)).mean()
            adam.zero_grad()
            loss.backward()
            adam.step()
            if held is not None and (step + 1) % EARLY_STOP_EVERY == 0:
                with torch.no_grad():
                    h_late, h_early = scorer(xt[held_rows]).squeeze(-1).chunk(2)
                    misordered = float((h_late <= h_early).double().mean())
                if previous - misordered < config.early_stop:
                    break
                previous = misordered
        with torch.no_grad():
            blocks = [scorer(xt[i : i + SCORE_ROWS]).squeeze(-1) for i in range(0, len(xt), SCORE_ROWS)]
            score = torch.cat(blocks).double().numpy()
    finally:
        torch.set_num_threads(threads)
        torch.set_flush_denormal(flushing)  # as the caller had it (numpy in this thread shares the mode)
    return score


def _flushes_subnormals(torch) -> bool:
    """Whether this thread flushes subnormal floats to zero (torch can set the mode but not read it)."""
    return float(torch.tensor([1e-40], dtype=torch.float32).mul(1.0)) == 0.0


class _Adam:
    """Adam (Kingma & Ba) with torch's defaults, the same floats as ``torch.optim.Adam`` on CPU.

    It is the arithmetic of torch's single-tensor CPU path, step for step: ``torch.optim`` imports
    ``torch._dynamo`` on first use, which costs 1-4 s of start-up (more without a bytecode cache) for a
    five-tensor optimiser. ``tests/engine/test_performance.py`` checks it against ``torch.optim.Adam``.
    """

    def __init__(self, params: list, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        import torch

        self.params, self.lr, self.betas, self.eps, self.steps = params, lr, betas, eps, 0
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def step(self) -> None:
        import torch

        beta1, beta2 = self.betas
        self.steps += 1
        step_size = self.lr / (1 - beta1**self.steps)
        correction2_sqrt = (1 - beta2**self.steps) ** 0.5
        with torch.no_grad():
            for p, m, v in zip(self.params, self.m, self.v, strict=True):
                g = p.grad
                m.lerp_(g, 1 - beta1)
                v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
                p.addcdiv_(m, (v.sqrt() / correction2_sqrt).add_(self.eps), value=-step_size)


def learned_phase(
    state: np.ndarray, episode: np.ndarray, config: PhaseConfig, seed: int, progress: bool = False
) -> np.ndarray:
    """The paper's phase: :func:`ranking_scores` normalised to [0, 1] by ``config.normalise`` (Sec. 3.2)."""
    score = ranking_scores(state, episode, config, seed, progress)
    return normalise_scores(score, episode, config.normalise, config.quantile)


def _dtw_backtrack(cost: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DTW of a batch of padded queries against one reference: the matched (demo, frame, ref frame) pairs.

    ``cost``: (n, T, R) local costs, query b valid in rows < lengths[b]. Steps (1, 1), (1, 0), (0, 1), both
    ends pinned. The row recurrence D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1]) is solved
    for a whole row at once: with a_j = min(D[i-1, j-1], D[i-1, j]) and S the row's cumulative cost,
    D[i, j] = S_j + min_{k <= j} (a_k - S_{k-1}), a cumulative minimum. O(n T R), vectorised over demos and
    reference frames; the backtrack steps all demos together (ties prefer the diagonal).
    """
    n, t_max, r = cost.shape
    acc = np.empty_like(cost)
    acc[:, 0] = np.cumsum(cost[:, 0], axis=1)
    for i in range(1, t_max):  # a loop over frames of the batch, vectorised over demos and the reference
        prev = acc[:, i - 1]
        a = prev.copy()
        a[:, 1:] = np.minimum(prev[:, 1:], prev[:, :-1])
        row = np.cumsum(cost[:, i], axis=1)
        acc[:, i] = row + np.minimum.accumulate(a - (row - cost[:, i]), axis=1)

    demo = np.arange(n)
    at_i, at_j = lengths - 1, np.full(n, r - 1)
    active = np.ones(n, dtype=bool)
    out_b, out_i, out_j = [], [], []
    while active.any():
        b = demo[active]
        bi, bj = at_i[b], at_j[b]
        out_b.append(b)
        out_i.append(bi)
        out_j.append(bj)
        diag = np.where((bi > 0) & (bj > 0), acc[b, np.maximum(bi - 1, 0), np.maximum(bj - 1, 0)], np.inf)
        up = np.where(bi > 0, acc[b, np.maximum(bi - 1, 0), bj], np.inf)
        left = np.where(bj > 0, acc[b, bi, np.maximum(bj - 1, 0)], np.inf)
        move = np.argmin(np.stack([diag, up, left]), axis=0)
        at_i[b] = bi - (move <= 1)
        at_j[b] = bj - (move != 1)
        active[b] = (bi > 0) | (bj > 0)
    return np.concatenate(out_b), np.concatenate(out_i), np.concatenate(out_j)


def aligned_phase(state: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """Phase by aligning every demo to a reference demo with dynamic time warping (not in the paper).

    The reference is the demo of median length (the first such). Cost: Euclidean distance between
    standardised states (as the learned phase sees them). Each reference frame j gets the consensus time
    c[j] = mean over demos of the normalised frame index t / (T_i - 1) of the frames matched to it (so the
    reference's own pace does not set the phase), rescaled to [0, 1]; a frame's phase is the mean c[j] of
    its matches. A DTW path is monotone and pinned at both ends, so every demo's phase rises from 0 to 1
    even when it returns to its start state or revisits states; the alignment uses the frame order, which
    the curation phase may (it never reaches the policy). O(T_ref * T_i) per demo, batched in numpy.
    """
    z = standardise(state)
    starts, lengths = episode_runs(episode)
    n_demos = len(starts)
    by_length = np.argsort(lengths, kind="stable")
    ref = int(by_length[(n_demos - 1) // 2])
    z_ref = z[starts[ref] : starts[ref] + lengths[ref]]
    r = len(z_ref)
    sq_ref = np.sum(z_ref**2, axis=1)

    frame_of, ref_of, demo_of = [], [], []
    start = 0
    while start < n_demos:  # chunks of demos of similar length, a bounded cost tensor each
        t_max = int(lengths[by_length[start]])
        stop = start + 1
        while stop < n_demos:
            longer = max(t_max, int(lengths[by_length[stop]]))
            if (stop - start + 1) * longer * r > DTW_CHUNK_ELEMENTS:
                break
            t_max, stop = longer, stop + 1
        chunk = by_length[start:stop]
        query = np.zeros((len(chunk), t_max, z.shape[1]))
        for k, d in enumerate(chunk):  # a loop over demos, not frames
            query[k, : lengths[d]] = z[starts[d] : starts[d] + lengths[d]]
        cost = (query.reshape(-1, query.shape[2]) @ (-2.0 * z_ref.T)).reshape(len(chunk), t_max, r)
        cost += np.sum(query**2, axis=2)[:, :, None]
        cost += sq_ref
        np.sqrt(np.maximum(cost, 0.0, out=cost), out=cost)  # Euclidean distance between standardised states
        b, i, j = _dtw_backtrack(cost, lengths[chunk])
        demo_of.append(chunk[b])
        frame_of.append(starts[chunk[b]] + i)
        ref_of.append(j)
        start = stop
    demo_of, frame_of, ref_of = np.concatenate(demo_of), np.concatenate(frame_of), np.concatenate(ref_of)

    t_norm = (frame_of - starts[demo_of]) / np.maximum(lengths[demo_of] - 1, 1)
    key = demo_of * r + ref_of  # per (demo, reference frame): mean normalised time of its matches
    count = np.bincount(key, minlength=n_demos * r).reshape(n_demos, r)
    mean_t = np.bincount(key, weights=t_norm, minlength=n_demos * r).reshape(n_demos, r) / np.maximum(
        count, 1
    )
    consensus = mean_t.mean(axis=0)
    span = consensus[-1] - consensus[0]
    consensus = (consensus - consensus[0]) / span if span > 0 else np.linspace(0.0, 1.0, r)
    hits = np.bincount(frame_of, minlength=len(episode))
    phase = np.bincount(frame_of, weights=consensus[ref_of], minlength=len(episode)) / np.maximum(hits, 1)
    return np.clip(phase, 0.0, 1.0)


def cyclic_phase(state: np.ndarray, episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cycle fraction in [0, 1) of the state's dominant oscillation, and its turns (not in the paper).

    For periodic tasks (a gait): :func:`pacer_curate.phase_quality.oscillation_turns` gives the angle of the
    first two standardised principal components, unwrapped within each demo and turning forward; the phase
    is that angle as a fraction of a cycle, so bins lie on the circle and the consensus is per gait phase
    (bin 0 and bin B - 1 are neighbours). Returns (phase, turns), turns the unwrapped angle in cycles.
    """
    turns = oscillation_turns(standardise(state), episode)
    phase = np.mod(turns, 1.0)
    return np.where(phase >= 1.0, 0.0, phase), turns


def _report(
    phase: np.ndarray,
    episode: np.ndarray,
    bins: int,
    geometry: dict,
    config: PhaseConfig,
    method: str,
    turns: np.ndarray | None = None,
    normalise: str | None = None,
) -> dict:
    report = phase_quality(
        phase,
        episode,
        bins,
        geometry,
        method=method,
        cyclic=turns is not None,
        turns=turns,
        min_tau=config.min_tau,
        min_span=config.min_span,
    )
    report["normalise"] = normalise
    report["cyclic"] = turns is not None
    return report


def _summary(report: dict) -> dict:
    keys = ("method", "normalise", "verdict", "kendall_tau_median", "bin_span_min", "frac_without_support")
    return {k: report[k] for k in keys}


def estimate_phase_report(
    state: np.ndarray,
    episode: np.ndarray,
    config: PhaseConfig,
    seed: int,
    bins: int = 96,
    progress: bool = False,
) -> tuple[np.ndarray, dict]:
    """PHASEESTIMATE of Algorithm 1 with its quality report (:mod:`pacer_curate.phase_quality`).

    ``method='auto'`` (not in the paper) trains the paper's learned phase first and keeps it when its
    verdict is ``ok`` (then it is bit-identical to ``method='learned'``). When it is only ``compressed`` or
    ``unsupported``, it tries the same scores normalised ``quantile`` and ``per_demo``; otherwise the
    cyclic phase when the state is periodic, then the aligned phase. The first candidate with verdict ``ok``
    wins, else the one with the highest median Kendall tau. The report records the method used, the
    reason (``reason``) and every candidate tried (``candidates``). Deterministic given ``seed``.
    """
    geometry = state_geometry(state, episode)
    requested = config.method
    if requested == "time":
        phase = time_phase(episode, config.horizon)
        report = _report(phase, episode, bins, geometry, config, "time")
    elif requested == "aligned":
        phase = aligned_phase(state, episode)
        report = _report(phase, episode, bins, geometry, config, "aligned")
    elif requested == "cyclic":
        phase, turns = cyclic_phase(state, episode)
        report = _report(phase, episode, bins, geometry, config, "cyclic", turns=turns)
    else:
        score = ranking_scores(state, episode, config, seed, progress)
        phase = normalise_scores(score, episode, config.normalise, config.quantile)
        report = _report(phase, episode, bins, geometry, config, "learned", normalise=config.normalise)
        if requested == "auto":
            return _auto(state, episode, bins, geometry, config, score, phase, report)
    report["requested"] = requested
    report["reason"] = f"--phase-method {requested}"
    report["candidates"] = [_summary(report)]
    return phase, report


def _auto(
    state: np.ndarray,
    episode: np.ndarray,
    bins: int,
    geometry: dict,
    config: PhaseConfig,
    score: np.ndarray,
    phase: np.ndarray,
    report: dict,
) -> tuple[np.ndarray, dict]:
    """The fallbacks of ``method='auto'`` after the learned phase (see :func:`estimate_phase_report`)."""
    tried = [(phase, report)]
    first = report
    revisiting = report["seam"]["detected"] or report["revisits"]["detected"]
    if report["verdict"] in ("compressed", "unsupported") and not revisiting:  # offsets or outliers
        for how in ("quantile", "per_demo"):
            if how != config.normalise and tried[-1][1]["verdict"] != "ok":
                alt = normalise_scores(score, episode, how, config.quantile)
                tried.append((alt, _report(alt, episode, bins, geometry, config, "learned", normalise=how)))
    if tried[-1][1]["verdict"] != "ok" and first["periodic"]["detected"]:
        alt, turns = cyclic_phase(state, episode)
        tried.append((alt, _report(alt, episode, bins, geometry, config, "cyclic", turns=turns)))
    if tried[-1][1]["verdict"] != "ok":
        alt = aligned_phase(state, episode)
        tried.append((alt, _report(alt, episode, bins, geometry, config, "aligned")))
    ok = [k for k, (_, r) in enumerate(tried) if r["verdict"] == "ok"]
    pick = ok[0] if ok else int(np.argmax([r["kendall_tau_median"] or -1.0 for _, r in tried]))
    phase, chosen = tried[pick]
    if pick == 0 and ok:
        reason = "the learned phase is monotone and spread (verdict ok)"
    else:
        cause = (first["warning"] or first["verdict"]).split("; use")[0].removeprefix("phase: ")
        reason = f"learned phase rejected ({first['verdict']}): {cause}"
        if not ok:
            reason += "; no candidate is ok, so the one with the highest median Kendall tau is used"
    chosen = dict(chosen)
    chosen["requested"] = "auto"
    chosen["reason"] = reason
    chosen["candidates"] = [_summary(r) for _, r in tried]
    return phase, chosen


def estimate_phase(
    state: np.ndarray, episode: np.ndarray, config: PhaseConfig, seed: int, progress: bool = False
) -> np.ndarray:
    """PHASEESTIMATE of Algorithm 1 (the phase of :func:`estimate_phase_report`, B = 96 for ``auto``)."""
    return estimate_phase_report(state, episode, config, seed, progress=progress)[0]


def phase_rate(phase: np.ndarray, episode: np.ndarray, window: int = 9, cyclic: bool = False) -> np.ndarray:
    """Local d tau / dt per frame (central differences, moving average over ``window`` frames).

    Used by the pace-normalised residual. Rates are floored at 10% of the median positive rate, so that
    pauses and phase noise do not blow up the per-unit-phase action. A ``cyclic`` phase is unwrapped within
    each demo first (its wrap from 1 to 0 is not a step back).
    """
    starts, lengths = episode_runs(episode)
    rate = np.zeros_like(phase, dtype=np.float64)
    kernel = np.ones(window) / window
    for s, n in zip(starts, lengths, strict=True):  # a loop over demos, not frames
        if n < 2:
            continue
        run = np.unwrap(phase[s : s + n], period=1.0) if cyclic else phase[s : s + n]
        d = np.gradient(run)
        pad = np.pad(d, window // 2, mode="edge")
        rate[s : s + n] = np.convolve(pad, kernel, mode="valid")[:n]
    positive = rate[rate > 0]
    floor = 0.1 * float(np.median(positive)) if positive.size else 1.0
    return np.maximum(rate, floor)
