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

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from pacer_curate.config import PhaseConfig, PhaseNorm
from pacer_curate.phase_quality import oscillation_turns, phase_quality, standardise, state_geometry
from pacer_curate.stats import episode_runs

DTW_CHUNK_ELEMENTS = 4_000_000
"""Cost entries (demos x frames x reference frames) aligned at once: bounds the aligned phase's memory."""
EARLY_STOP_EVERY, EARLY_STOP_PAIRS = 25, 4096
"""With --phase-early-stop: check the held-out pair loss every this many Adam steps, on this many pairs."""
SCORER_STREAM = 1
"""Second entry of the seed sequence [seed, SCORER_STREAM] that initialises g_psi (the pairs use seed)."""
SCORER_BLOCK_ROWS = 1024
"""Rows per block of g_psi's passes (the last block takes the remainder): the blocks, and so the floats, are
the same whatever the number of threads that share them."""
SCORER_THREADS = 2
"""Threads that share g_psi's row blocks (numpy's kernels release the GIL): ~1.4x per Adam step on 4096
rows; Python's share of a step leaves little for more."""
SCORE_ROWS = 8192
"""Frames scored per forward pass of g_psi: 2-3x faster than one batch and without the (N, hidden)
activations of all frames at once (1M x 64 float32 = 256 MB per layer). The same scores as one batch to
float32 rounding: a row's last bit can depend on how its GEMM is split into kernel tiles and threads, which
depends on the block's row count and on the CPU (on the AVX-512 machine that chose this power of 2 the
floats were identical; on an AVX2 one, rows of a remainder tile differ by an ulp). A given block size and
machine always give the same bytes."""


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
    state: np.ndarray,
    episode: np.ndarray,
    config: PhaseConfig,
    seed: int,
    progress: bool = False,
    jobs: int | None = None,
) -> np.ndarray:
    """Train the scorer g_psi with the pairwise logistic ranking loss and return g_psi(x) of every frame.

    L_rank = mean over sampled pairs t > t' of log(1 + exp(m - (g(x_t) - g(x_t')))) (Sec. 3.2), on states
    standardised per dimension; Adam; everything seeded. g_psi is a float32 MLP in numpy (:class:`Scorer`),
    trained on one BLAS thread in fixed blocks of rows that up to ``SCORER_THREADS`` threads share (at most
    ``jobs``; None: the usable cores), so the scores do not depend on the machine's core count. With
    ``config.early_stop`` > 0 (not in the paper) training stops once the 0-1 loss on held-out pairs (the
    share ranked against time; the pairs are drawn after the training pairs, so these are unchanged) falls
    by less than ``early_stop`` over ``EARLY_STOP_EVERY`` steps: the steps run are then a prefix of the full
    run. (The logistic loss itself keeps falling as g_psi grows, so it is no stopping signal.)
    """
    from threadpoolctl import threadpool_limits  # a dependency of scikit-learn
    from tqdm.auto import tqdm

    from pacer_curate.consensus import resolve_jobs

    x = np.asarray(state, dtype=np.float32)
    mean, std = x.mean(axis=0), x.std(axis=0)
    x = (x - mean) / np.where(std > 1e-12, std, 1.0)
    rng = np.random.default_rng(seed)
    early, late = sample_pairs(episode, config.steps * config.pairs_per_step, rng)
    held = sample_pairs(episode, EARLY_STOP_PAIRS, rng) if config.early_stop > 0 else None
    threads = min(SCORER_THREADS, resolve_jobs(jobs))
    scorer = Scorer.init(x.shape[1], config.hidden, seed)
    adam = Adam(scorer.params, lr=config.lr)
    e_all, l_all = early.reshape(config.steps, -1), late.reshape(config.steps, -1)
    held_rows = np.concatenate([held[1], held[0]]) if held is not None else None
    previous = np.inf
    helpers = ThreadPoolExecutor(threads - 1) if threads > 1 else nullcontext()
    with threadpool_limits(limits=1), helpers as pool:  # a tiny MLP: BLAS threads only add overhead
        scorer.pool, scorer.threads = pool, threads
        for step in tqdm(range(config.steps), desc="phase (ranking loss)", disable=not progress, leave=False):
            rows = np.concatenate([l_all[step], e_all[step]])
            batch = x[rows]
            g = scorer.forward(batch)
            g_late, g_early = g[: len(rows) // 2], g[len(rows) // 2 :]
            # d/d(diff) of mean softplus(m - diff) is -sigmoid(m - diff) / pairs
            d_diff = np.float32(config.margin) - (g_late - g_early)
            d_diff = -_sigmoid(d_diff, d_diff) / np.float32(len(d_diff))
            adam.step(scorer.backward(batch, np.concatenate([d_diff, -d_diff])))
            if held_rows is not None and (step + 1) % EARLY_STOP_EVERY == 0:
                h = scorer.forward(x[held_rows])
                misordered = float(np.mean(h[: len(h) // 2] <= h[len(h) // 2 :]))
                if previous - misordered < config.early_stop:
                    break
                previous = misordered
        blocks = [scorer.forward(x[i : i + SCORE_ROWS]) for i in range(0, len(x), SCORE_ROWS)]
        scorer.pool, scorer.threads = None, 1
    return np.concatenate(blocks).astype(np.float64) if blocks else np.zeros(0)


def _each(fn: Callable[[slice], None], blocks: list[slice]) -> None:
    for r in blocks:
        fn(r)


def _sigmoid(h: np.ndarray, out: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-h)) into ``out``, as 0.5 (1 + tanh(h / 2)): no overflow, and exactly 0 deep in the lower
    tail, where the exp form gives subnormal floats (slow on a CPU, and they would carry on into the
    gradients)."""
    np.multiply(h, np.float32(0.5), out=out)
    np.tanh(out, out=out)
    out += np.float32(1.0)
    out *= np.float32(0.5)
    return out


@dataclass
class Scorer:
    """g_psi: Linear(d, hidden), SiLU, Linear(hidden, hidden), SiLU, Linear(hidden, 1), float32, with the
    forward and backward passes written out (a five-tensor network needs no autograd engine, and torch costs
    ~450 MB and seconds of import). ``params`` = [W1, b1, W2, b2, W3, b3], each W as (out, in).
    ``tests/engine/test_phase_methods.py`` checks the gradients against torch's autograd.

    The passes write into (rows, hidden) buffers kept between calls of the same batch size: allocating
    fresh 1 MB arrays at every step costs more than the arithmetic (the allocator returns them to the
    system and page-faults them back)."""

    params: list[np.ndarray]
    pool: ThreadPoolExecutor | None = field(default=None, repr=False)
    """Where ``threads - 1`` of the threads that share the row blocks run (None: this thread alone)."""
    threads: int = 1
    _work: dict[int, list[np.ndarray]] = field(default_factory=dict, repr=False)

    @classmethod
    def init(cls, dims: int, hidden: int, seed: int) -> Scorer:
        """torch.nn.Linear's default initialisation: weights and biases U(-1/sqrt(fan_in), 1/sqrt(fan_in)),
        drawn from their own stream of ``seed`` (the training pairs keep theirs)."""
        rng = np.random.default_rng([seed, SCORER_STREAM])
        params = []
        for fan_in, fan_out in ((dims, hidden), (hidden, hidden), (hidden, 1)):
            bound = 1.0 / np.sqrt(fan_in)
            params.append(rng.uniform(-bound, bound, (fan_out, fan_in)).astype(np.float32))
            params.append(rng.uniform(-bound, bound, fan_out).astype(np.float32))
        return cls(params)

    def _buffers(self, rows: int) -> list[np.ndarray]:
        """Eight (rows, hidden) float32 buffers: h1, s1, a1, h2, s2, a2 of the forward pass, dh1, dh2."""
        if rows not in self._work:
            hidden = self.params[1].size
            self._work[rows] = [np.empty((rows, hidden), dtype=np.float32) for _ in range(8)]
        return self._work[rows]

    def _each_block(self, fn: Callable[[slice], None], rows: int) -> None:
        """``fn(r)`` for every ``SCORER_BLOCK_ROWS`` block ``r`` of ``rows``, the blocks dealt round the
        threads (this one first). Rows are independent in the passes, so each block writes its own rows."""
        size, count = SCORER_BLOCK_ROWS, max(1, rows // SCORER_BLOCK_ROWS)
        blocks = [slice(k * size, (k + 1) * size) for k in range(count - 1)]
        blocks.append(slice((count - 1) * size, rows))  # the last one takes the remainder
        if self.pool is None or count == 1:
            _each(fn, blocks)
            return
        shares = [blocks[k :: self.threads] for k in range(self.threads)]
        futures = [self.pool.submit(_each, fn, share) for share in shares[1:] if share]
        _each(fn, shares[0])
        for future in futures:
            future.result()

    def forward(self, x: np.ndarray) -> np.ndarray:
        """g_psi(x), (rows,) float32, for float32 rows ``x``; :meth:`backward` reads this call's buffers."""
        w1, b1, w2, b2, w3, b3 = self.params
        work = self._buffers(len(x))
        g = np.empty(len(x), dtype=np.float32)

        def block(r: slice) -> None:
            h1, s1, a1, h2, s2, a2 = (b[r] for b in work[:6])
            np.matmul(x[r], w1.T, out=h1)
            h1 += b1
            np.multiply(h1, _sigmoid(h1, s1), out=a1)  # SiLU
            np.matmul(a1, w2.T, out=h2)
            h2 += b2
            np.multiply(h2, _sigmoid(h2, s2), out=a2)
            g[r] = a2 @ w3[0] + b3[0]

        self._each_block(block, len(x))
        return g

    def backward(self, x: np.ndarray, dg: np.ndarray) -> list[np.ndarray]:
        """Gradients of sum(dg * g_psi(x)) over ``params``, after :meth:`forward` of the same ``x``.

        silu'(h) = s (1 + h (1 - s)) with s = sigmoid(h). The per-row factors go by blocks; the sums over
        rows are whole-batch products (their floats do not depend on the blocks)."""
        _, _, w2, _, w3, _ = self.params
        work = self._buffers(len(x))
        one = np.float32(1.0)

        def block(r: slice) -> None:
            h1, s1, _, h2, s2, _, dh1, dh2 = (b[r] for b in work)
            for h, s, dh in ((h2, s2, dh2), (h1, s1, dh1)):  # dh = silu'(h), in place
                np.subtract(one, s, out=dh)
                dh *= h
                dh += one
                dh *= s
            dh2 *= np.multiply.outer(dg[r], w3[0])
            dh1 *= dh2 @ w2

        self._each_block(block, len(x))
        _, _, a1, _, _, a2, dh1, dh2 = work
        w2_grad = self.pool.submit(np.matmul, dh2.T, a1) if self.pool else None  # the largest product
        w1_grad = dh1.T @ x
        return [
            w1_grad,
            dh1.sum(axis=0),
            w2_grad.result() if w2_grad else dh2.T @ a1,
            dh2.sum(axis=0),
            (dg @ a2)[None, :],
            dg.sum(keepdims=True),
        ]


class Adam:
    """Adam (Kingma & Ba) with torch's defaults (betas 0.9, 0.999, eps 1e-8, no weight decay), in place on
    float32 arrays: the update of ``torch.optim.Adam`` up to float32 rounding (torch's kernels fuse some
    operations; ``tests/engine/test_phase_methods.py`` compares the two)."""

    def __init__(
        self,
        params: list[np.ndarray],
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ):
        self.params, self.lr, self.betas, self.eps, self.steps = params, lr, betas, eps, 0
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]

    def step(self, grads: list[np.ndarray]) -> None:
        beta1, beta2 = self.betas
        self.steps += 1
        step_size = np.float32(self.lr / (1 - beta1**self.steps))
        correction2_sqrt = np.float32((1 - beta2**self.steps) ** 0.5)
        for p, m, v, g in zip(self.params, self.m, self.v, grads, strict=True):
            m += (g - m) * np.float32(1 - beta1)
            v *= np.float32(beta2)
            v += np.float32(1 - beta2) * g * g
            p -= step_size * m / (np.sqrt(v) / correction2_sqrt + np.float32(self.eps))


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
    jobs: int | None = None,
) -> tuple[np.ndarray, dict]:
    """PHASEESTIMATE of Algorithm 1 with its quality report (:mod:`pacer_curate.phase_quality`).

    ``jobs``: threads for the learned phase's scorer (:func:`ranking_scores`; the same floats whatever the
    number).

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
        score = ranking_scores(state, episode, config, seed, progress, jobs)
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
