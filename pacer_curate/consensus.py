"""Consensus and trust beyond the paper (all "not in the paper"): a state-conditioned anchor, pooled evidence.

The paper's anchor alpha_a^(-i)[b] (Sec. 3.4) is the median action of the *other* demos at the same phase,
whatever state the frame is in. An operator closes the loop on the state: a frame that is off the path
(after a slip, or just a demo that runs a little wide) carries a corrective command that the phase-only
median does not have, so its residual is large, its trust low, and the repair of Sec. 3.5 pulls its label
toward the phase-only consensus: the corrective feedback is stripped from the labels. This module conditions
the anchor on the state (Sec. "State-conditioned anchor" of docs/method.md):

    alpha_a^(-i)[b], alpha_s^(-i)[b]   LOO medians of the other demos' actions and states in bin b
    G  = argmin_G sum_f v_f ||(a_f - alpha_a^(-i)[b_f]) - G (x_f - alpha_s^(-i)[b_f])||^2 + ridge    (IRLS)
    a_hat = alpha_a^(-i)[b] + G (x - alpha_s^(-i)[b])                       the state-conditioned anchor
    r = ||a - a_hat||                                                       (or the windowed residual)
    z = max(r - median r^(-i)[b], 0) / (MAD^(-i)[b] + eps)                 over the other demos' frames
    w = max(Tukey_c(z), w_min)

and pools the evidence over neighbouring frames of the same demo (a slip is a segment, not a frame):

* ``pool="residual"``: r is the norm of the residual *vector* averaged over a centred window of the demo
  (a matched filter for a constant slip bias: the operator's white noise averages out, the bias does not);
* ``pool="median"``: z is replaced by its running median over the window (an isolated noisy frame is
  ignored, a segment at least half a window long keeps its evidence).

Every function is vectorised over frames (loops run over bins, demos or IRLS iterations only) and
deterministic; nothing here draws random numbers.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
import signal
import sys
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits  # a dependency of scikit-learn

from pacer_curate.stats import MAD_SCALE, bin_rows, episode_runs
from pacer_curate.trust import LooStats, StatsFn, loo_statistics, pooled_statistics, tukey_weight

_WINDOW_ELEMENTS = 4_000_000
"""Bound on the (frames x window x dims) block of a running median."""
_RANK_FILTER_ELEMENTS = 50_000_000
"""(frames x window x dims) of a running median above which SciPy's rank filter takes the inner frames:
below it numpy's partition of each window is quicker than importing scipy.ndimage (~0.3 s)."""
_PROJECT_QUERIES = 128
"""Queries matched on the demos' polylines at once (small blocks stay in cache)."""
_FORK_PAIRS = 5_000_000
"""(query, candidate) pairs of the aligned statistics below which one process beats forking workers."""


def scale_of(values: np.ndarray) -> np.ndarray:
    """Per-column robust scale: 1.4826 MAD, falling back to the std, then to 1 (never 0)."""
    # each column contiguous (medians 1.4-4x faster), partitioned in place (a median and a MAD are order
    # statistics: the order the first median leaves does not change the second); the same floats
    columns = np.ascontiguousarray(values.T)
    med = np.median(columns, axis=1, overwrite_input=True)
    np.abs(np.subtract(columns, med[:, None], out=columns), out=columns)
    mad = MAD_SCALE * np.median(columns, axis=1, overwrite_input=True)
    del columns
    std = values.std(axis=0)
    scale = np.where(mad > 1e-12, mad, std)
    return np.where(scale > 1e-12, scale, 1.0)


def _centred_tukey(residual: np.ndarray, c: float) -> np.ndarray:
    """IRLS weights: Tukey biweight of the centred robust z of a set of residual norms (no floor)."""
    med = np.median(residual)
    mad = MAD_SCALE * np.median(np.abs(residual - med))
    if mad <= 1e-12:
        return np.ones_like(residual)
    z = np.maximum(residual - med, 0.0) / mad
    return np.where(z <= c, (1.0 - (z / c) ** 2) ** 2, 0.0)


def _ridge_solve(u: np.ndarray, y: np.ndarray, v: np.ndarray, ridge: float) -> np.ndarray:
    """argmin_B sum_f v_f ||y_f - B u_f||^2 + lam ||B||^2, lam = ridge tr(U'VU) / d_x; B is (d_y, d_x)."""
    uv = u * v[:, None]
    gram = uv.T @ u
    lam = ridge * np.trace(gram) / max(u.shape[1], 1)
    gram[np.diag_indices_from(gram)] += lam + 1e-12
    return np.linalg.solve(gram, uv.T @ y).T


def robust_gain(
    dx: np.ndarray,
    da: np.ndarray,
    *,
    ridge: float,
    tukey_c: float = 4.685,
    iters: int = 5,
    overwrite_dx: bool = False,
) -> np.ndarray:
    """The state-feedback map G of the state-conditioned anchor, by ridge-regularised Tukey IRLS.

    Fits da ~ G dx, with dx = x - alpha_s^(-i)[b] and da = a - alpha_a^(-i)[b] (not in the paper). The
    state deviations are scaled per dimension by their robust scale first, so the ridge
    lam = ``ridge`` * (mean eigenvalue of the weighted scaled Gram matrix) is unit-free and shrinks the
    directions in which the demos barely vary (many state dimensions, few demos) toward G = 0, i.e. toward
    the paper's phase-only anchor. IRLS starts from the unit-weight ridge fit; each of ``iters`` rounds
    weights frames by the Tukey biweight of the centred z of their residual norms, so slip frames do not
    bend G.

    Args:
        dx: (n, d_x) state deviations; da: (n, d_a) action deviations (rows without support removed).
        overwrite_dx: scale ``dx`` in place (no (n, d_x) copy; for a caller's temporary).

    Returns:
        G: (d_a, d_x), in the original (unscaled) units.
    """
    if dx.shape[0] < 2:
        return np.zeros((da.shape[1], dx.shape[1]))
    scale = scale_of(dx)
    u = np.divide(dx, scale, out=dx if overwrite_dx else None)
    v = np.ones(len(u))
    g = _ridge_solve(u, da, v, ridge)
    for _ in range(iters):
        fit = u @ g.T
        v = _centred_tukey(_row_norms(np.subtract(da, fit, out=fit)), tukey_c)
        del fit  # before the solve's own (n, d_x) temporary
        if v.sum() <= 0:
            break
        g = _ridge_solve(u, da, v, ridge)
    return g / scale[None, :]


def per_bin_gain(
    dx: np.ndarray,
    da: np.ndarray,
    bin_index: np.ndarray,
    bins: int,
    g_global: np.ndarray,
    *,
    prior: float,
    tukey_c: float = 4.685,
) -> np.ndarray:
    """G_b per bin, shrunk toward the global G (``state_gain='per_bin'``; not in the paper).

    G_b = argmin sum_{f in b} v_f ||da_f - G dx_f||^2 + lam_b ||G - G_global||^2 (scaled units), with
    lam_b = ``prior`` * tr(U_b' V U_b) / d_x, v_f the Tukey weights of the global fit's residuals. One
    (d_x x d_x) solve per bin, all bins batched. Returns (bins, d_a, d_x); empty bins get G_global.
    """
    d_a, d_x = da.shape[1], dx.shape[1]
    out = np.broadcast_to(g_global, (bins, d_a, d_x)).copy()
    if dx.shape[0] < 2:
        return out
    scale = scale_of(dx)
    u = dx / scale
    gs = g_global * scale[None, :]  # the global map in scaled units
    v = _centred_tukey(np.linalg.norm(da - u @ gs.T, axis=1), tukey_c)
    grams = np.zeros((bins, d_x, d_x))
    rhs = np.zeros((bins, d_x, d_a))
    uv = u * v[:, None]
    np.add.at(grams, bin_index, uv[:, :, None] * u[:, None, :])
    np.add.at(rhs, bin_index, uv[:, :, None] * da[:, None, :])
    lam = prior * np.trace(grams, axis1=1, axis2=2) / d_x + 1e-9 * (1.0 + np.trace(grams, axis1=1, axis2=2))
    eye = np.eye(d_x)[None]
    grams = grams + lam[:, None, None] * eye
    rhs = rhs + lam[:, None, None] * gs.T[None]
    filled = np.bincount(bin_index, minlength=bins) > 0
    sol = np.linalg.solve(grams[filled], rhs[filled])  # (k, d_x, d_a)
    out[filled] = np.transpose(sol, (0, 2, 1)) / scale[None, None, :]
    return out


def _masked_median(values: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Median over axis 1 of (n, m, d) ``values`` where ``keep`` (n, m) is True (>= 1 kept per row)."""
    n, m, d = values.shape
    block = np.empty((n, d, m))  # each row's m values contiguous: a fast sort along the last axis
    np.copyto(block, values.transpose(0, 2, 1))
    np.copyto(block, np.nan, where=~keep[:, None, :])
    block.sort(axis=2)  # NaN last
    count = keep.sum(axis=1)
    rows = np.arange(n)
    lo, hi = (count - 1) // 2, count // 2
    return 0.5 * (block[rows, :, lo] + block[rows, :, hi])


def aligned_statistics(
    state: np.ndarray,
    action: np.ndarray,
    bin_index: np.ndarray,
    episode: np.ndarray,
    bins: int,
    window: int,
    leave_one_out: bool = True,
    max_demos: int = 32,
    seed: int = 0,
    block: int = 1 << 22,
    jobs: int | None = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame LOO medians of the other demos' frames *nearest in state* (``align='nearest'``).

    For a frame of demo i in bin b, each other demo j contributes the one frame u*(j) nearest to x_{i,t}
    (Euclidean, states scaled per dimension by their robust scale) among its frames in bins b - window ..
    b + window; then alpha_a^(-i)(t) = median_j a_{j,u*(j)} and alpha_s^(-i)(t) = median_j x_{j,u*(j)}
    (coordinate-wise). This aligns the demos along the path inside the phase window, so a demo that is
    merely ahead or behind in time (pace) is compared with the others at the same place, not at the same
    phase (not in the paper).

    Cost: every query is compared with every candidate frame of the window. Where more than
    ``max_demos + 1`` demos reach a bin's window, a subset of ``max_demos + 1`` of them, drawn once per bin
    from ``seed``, votes (a frame of a chosen demo is judged by the other ``max_demos``); the median of 32
    votes is as robust as that of 200, and time and memory stay linear in the number of frames. Queries go
    in chunks of at most ``block`` (query, candidate) pairs, so memory is bounded whatever the size.

    With ``leave_one_out=False`` (the ablation) the frame's own demo votes too, where it is in the voting
    subset (its nearest point is the frame itself).

    ``jobs`` > 1 (None: every usable core) splits the bins among that many processes, forked so that they
    read the inputs without a copy and write their rows into shared memory; the bins are independent and
    balanced by queries x candidates, and the result is the same floats whatever the number (numpy's
    threads do not help here: its small-array kernels hold the GIL).

    Returns:
        alpha_a (N, d_a), alpha_s (N, d_x), support (N,) (number of other demos voting; 0 where none: NaN
        rows).
    """
    n, d_a = action.shape
    count = np.bincount(bin_index, minlength=bins)
    tasks = np.flatnonzero(count)
    bounds = np.r_[0, np.cumsum(count)]
    lo, hi = _window_rows(bounds, tasks, window)
    cost = count[tasks] * (hi - lo)  # queries x candidate frames of each bin (before subsampling voters)
    jobs = min(resolve_jobs(jobs), len(tasks))
    # worker processes write their bins' rows into memory shared with this one
    shared = jobs > 1 and cost.sum() >= _FORK_PAIRS
    alpha_a = _output((n, d_a), np.float64, np.nan, shared)
    alpha_s = _output(state.shape, np.float64, np.nan, shared)
    support = _output((n,), np.int64, 0, shared)
    ctx = _AlignContext(
        state, action, state / scale_of(state), episode, np.argsort(bin_index, kind="stable"), bounds,
        window, leave_one_out, max_demos, seed, block, alpha_a, alpha_s, support,
    )  # fmt: skip
    if not shared:
        for task in tasks:
            ctx.align_bin(int(task))
        return alpha_a, alpha_s, support
    # the bins are independent and each one's floats depend on it alone: any split gives the same rows
    share = np.minimum((np.cumsum(cost) - cost / 2) / cost.sum() * jobs, jobs - 1).astype(np.int64)
    groups = [[int(t) for t in tasks[share == j]] for j in range(jobs)]
    _run_forked(ctx, [g for g in groups if g])
    return alpha_a, alpha_s, support


def _window_rows(bounds: np.ndarray, b: np.ndarray | int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows [lo, hi) of the bin-sorted frames in bins b - window .. b + window (clipped to the bins)."""
    bins = len(bounds) - 1
    return bounds[np.maximum(b - window, 0)], bounds[np.minimum(b + window, bins - 1) + 1]


def resolve_jobs(jobs: int | None) -> int:
    """Worker processes for ``jobs``: None means every core this process may use; 1 off Linux."""
    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs must be at least 1 (got {jobs}); pass --jobs 1 for this process alone")
    if not sys.platform.startswith("linux"):
        return 1  # fork is missing (Windows) or unsafe once system frameworks are loaded (macOS)
    if multiprocessing.current_process().daemon:
        return 1  # e.g. a multiprocessing.Pool worker, which may not start processes of its own
    return len(os.sched_getaffinity(0)) if jobs is None else int(jobs)


def _output(shape: tuple[int, ...], dtype: type, fill: float, shared: bool) -> np.ndarray:
    """An array filled with ``fill``; with ``shared``, in anonymous memory that forked children write."""
    if not shared:
        return np.full(shape, fill, dtype=dtype)
    count = int(np.prod(shape))
    memory = mmap.mmap(-1, max(count * np.dtype(dtype).itemsize, 1))
    out: np.ndarray = np.frombuffer(memory, dtype=dtype, count=count).reshape(shape)
    out.fill(fill)
    return out


def _run_forked(ctx: _AlignContext, groups: list[list[int]]) -> None:
    """Align each group of bins in its own forked process (the first in this one); re-raise a failure.

    An error or an interrupt here stops the children; a child's error is reported in one line.
    """
    fork = multiprocessing.get_context("fork")
    children = []
    done = False
    try:
        for group in groups[1:]:
            receive, send = fork.Pipe(duplex=False)
            child = fork.Process(target=_align_child, args=(ctx, group, send), daemon=True)
            child.start()
            send.close()
            children.append((child, receive))
        with threadpool_limits(1, user_api="blas"):  # the processes fill the cores: one BLAS thread each
            for b in groups[0]:
                ctx.align_bin(b)
        done = True
    finally:
        errors = []
        for child, receive in children:
            if not done:
                child.terminate()
            try:
                message = receive.recv() if done else ""
            except EOFError:  # it died without a word (killed, out of memory)
                message = ""
            child.join()
            if child.exitcode != 0:
                errors.append(message or f"exit code {child.exitcode}")
    if errors:
        raise RuntimeError(f"aligned statistics: a worker process failed ({errors[0]}); rerun with --jobs 1")


def _align_child(ctx: _AlignContext, group: list[int], send) -> None:
    # the parent handles Ctrl-C and SIGTERM and stops its workers: a worker just ends, without a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        with threadpool_limits(1, user_api="blas"):
            for b in group:
                ctx.align_bin(b)
        send.send("")
    except BaseException as err:  # the parent reports it in one line; a traceback here would be a second
        send.send(f"{type(err).__name__}: {err}")
        sys.exit(1)


@dataclass
class _AlignContext:
    """The inputs and outputs of :func:`aligned_statistics`, and the work of one phase bin."""

    state: np.ndarray
    action: np.ndarray
    scaled: np.ndarray
    episode: np.ndarray
    order: np.ndarray  # frames sorted by bin (stable)
    bounds: np.ndarray  # bin b holds order[bounds[b] : bounds[b + 1]]
    window: int
    leave_one_out: bool
    max_demos: int
    seed: int
    block: int
    alpha_a: np.ndarray
    alpha_s: np.ndarray
    support: np.ndarray

    def __post_init__(self) -> None:
        self.buffers: dict[str, np.ndarray] = {}

    def align_bin(self, b: int) -> None:
        """The statistics of the frames of bin ``b`` (written into the output rows of those frames)."""
        episode, scaled = self.episode, self.scaled
        queries = self.order[self.bounds[b] : self.bounds[b + 1]]
        start, stop = _window_rows(self.bounds, b, self.window)
        cand = self.order[start:stop]
        demos = np.unique(episode[cand])
        if demos.size < 2:
            return
        if demos.size > self.max_demos + 1:
            rng = np.random.default_rng([self.seed, int(b)])
            demos = np.sort(rng.choice(demos, self.max_demos + 1, replace=False))
            cand = cand[np.isin(episode[cand], demos)]
        owner = np.searchsorted(demos, episode[cand])
        # padded (demos x candidates) table of frame indices
        per = np.bincount(owner, minlength=demos.size)
        sort = np.argsort(owner, kind="stable")
        slot = np.arange(cand.size) - np.repeat(np.r_[0, np.cumsum(per)[:-1]], per)
        table = np.full((demos.size, per.max()), -1)
        table[owner[sort], slot] = cand[sort]
        path = _Path(table, self.state, self.action, scaled, episode)
        # |c|^2, +inf in the padding slots: the distance there is +inf, never the nearest
        cand_sq = np.where(table.ravel() >= 0, np.sum(path.x**2, axis=1), np.inf)
        chunk = max(1, self.block // max(path.x.shape[0], demos.size * max(scaled.shape[1], path.a.shape[1])))
        first_slot = np.arange(demos.size) * table.shape[1]
        for lo in range(0, len(queries), chunk):
            qs = queries[lo : lo + chunk]
            query_x = scaled[qs]
            # ||q - c||^2 = |q|^2 + |c|^2 - 2 q.c, one matrix product per chunk, into reused buffers
            shape = (len(qs), path.x.shape[0])
            dist, cross = _buffer(self.buffers, "dist", shape), _buffer(self.buffers, "cross", shape)
            np.add(np.sum(query_x**2, axis=1)[:, None], cand_sq[None, :], out=dist)
            np.matmul(2.0 * query_x, path.x.T, out=cross)
            np.subtract(dist, cross, out=dist)
            nearest = np.argmin(dist.reshape(len(qs), demos.size, -1), axis=2)
            nearest += first_slot  # (q, demos): the slot of each demo's nearest frame
            keep = demos[None, :] != episode[qs][:, None]
            self.support[qs] = keep.sum(axis=1)
            if not self.leave_one_out:
                keep = np.ones_like(keep)
            ok = np.flatnonzero(self.support[qs] > 0)
            for s0 in range(0, ok.size, _PROJECT_QUERIES):  # cache-sized blocks of the chunk's queries
                rows = ok[s0 : s0 + _PROJECT_QUERIES]
                near_s, near_a = path.project(query_x[rows], nearest[rows])
                self.alpha_a[qs[rows]] = _masked_median(near_a, keep[rows])
                self.alpha_s[qs[rows]] = _masked_median(near_s, keep[rows])


def _buffer(buffers: dict[str, np.ndarray], name: str, shape: tuple[int, int]) -> np.ndarray:
    """A reused scratch array of ``shape`` (a fresh large array costs its page faults on every chunk)."""
    size = shape[0] * shape[1]
    if buffers.get(name) is None or buffers[name].size < size:
        buffers[name] = np.empty(size)
    return buffers[name][:size].reshape(shape)


class _Path:
    """The candidate frames of one bin window (slots of a padded table) and their two polyline segments.

    Everything that depends on the candidate alone (its state, action and scaled state, the segments to
    the previous and next frame of its demo and their squared lengths) is gathered once per bin into small
    arrays indexed by slot, so that matching a chunk of queries gathers from a few hundred kB instead of
    the whole dataset.
    """

    def __init__(
        self,
        table: np.ndarray,
        state: np.ndarray,
        action: np.ndarray,
        scaled: np.ndarray,
        episode: np.ndarray,
    ) -> None:
        frame = np.maximum(table, 0).ravel()
        n = len(episode)
        self.x = scaled[frame]  # (slots, d_x)
        self.s, self.a = state[frame], action[frame]
        self.steps: list[tuple[np.ndarray, ...]] = []
        moves_s, moves_a = [], []
        for step in (1, -1):
            other = np.clip(frame + step, 0, n - 1)
            valid = (episode[other] == episode[frame]) & (other != frame)
            seg = scaled[other] - self.x
            length2 = np.einsum("qd,qd->q", seg, seg)
            usable = valid & (length2 > 0)
            divisor = np.where(length2 > 0, length2, 1.0)
            self.steps.append((usable, seg, length2, divisor))
            moves_s.append(state[other] - self.s)
            moves_a.append(action[other] - self.a)
        # the state and action change along the segment to the next (slots 0 .. S-1) and to the previous
        # frame (slots S .. 2S-1): one gather for whichever segment a query is projected on
        self.move_s, self.move_a = np.concatenate(moves_s), np.concatenate(moves_a)

    def project(self, query: np.ndarray, nearest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest point of each other demo's *polyline* to the query (not only its nearest frame).

        For the nearest frame u of demo j, the query is projected on the segments (u-1, u) and (u, u+1)
        of the same demo; the closer projection gives the matched state and the linearly interpolated
        action. This removes the frame-spacing jitter of the nearest-frame match (a smooth anchor along
        the path). The segment is chosen first and the state and action interpolated once, on it.

        Args:
            query: (q, d_x) scaled query states; nearest: (q, D) slot of the nearest frame per other demo.

        Returns:
            (q, D, d_x) matched states and (q, D, d_a) matched actions (original units).
        """
        take = np.take
        offset = query[:, None, :] - take(self.x, nearest, axis=0)
        base_d = np.einsum("qjd,qjd->qj", offset, offset)
        best_d, best_t = base_d.copy(), np.zeros_like(base_d)
        moved = np.zeros(nearest.shape, dtype=bool)  # projected on a segment, not at the frame itself
        move = nearest.copy()  # the row of self.move_s / self.move_a of the chosen segment
        for k, (usable, seg, length2_slot, divisor) in enumerate(self.steps):
            length2 = take(length2_slot, nearest)
            dot = np.einsum("qjd,qjd->qj", offset, take(seg, nearest, axis=0))
            t = np.where(take(usable, nearest), np.clip(dot / take(divisor, nearest), 0.0, 1.0), 0.0)
            dist = base_d - 2.0 * t * dot + t**2 * length2  # ||offset - t seg||^2
            closer = dist < best_d
            np.copyto(best_d, dist, where=closer)
            np.copyto(best_t, t, where=closer)
            np.copyto(move, nearest + k * len(self.x), where=closer)
            moved |= closer
        best_s, best_a = take(self.s, nearest, axis=0), take(self.a, nearest, axis=0)
        if moved.any():
            where, t = moved[:, :, None], best_t[:, :, None]
            np.copyto(best_s, best_s + t * take(self.move_s, move, axis=0), where=where)
            np.copyto(best_a, best_a + t * take(self.move_a, move, axis=0), where=where)
        return best_s, best_a


@dataclass
class Consensus:
    """Per-frame anchor, residual, z and support of a consensus (NaN-free; unsupported rows: anchor = a)."""

    anchor: np.ndarray  # (N, d_a)
    residual: np.ndarray  # (N,)
    z: np.ndarray  # (N,)
    support: np.ndarray  # (N,) other demos in the bin
    gain: np.ndarray | None = None  # (d_a, d_x) or (B, d_a, d_x): the state map G (None: phase-only)
    weight: np.ndarray | None = None  # (N,) trust w, once computed
    repair_z: np.ndarray | None = None  # (N,) z of the repair's strength where it is not z's (None: z)


def window_mean(values: np.ndarray, episode: np.ndarray, window: int) -> np.ndarray:
    """Mean of ``values`` (N, ...) over a centred window of ``window`` frames, truncated at demo ends.

    Frames must be sorted by (episode, frame). Cumulative sums, no loop over frames.
    """
    if window <= 1:
        return values.copy()
    h = window // 2
    starts, lengths = episode_runs(episode)
    start = np.repeat(starts, lengths)
    end = np.repeat(starts + lengths, lengths)  # exclusive
    idx = np.arange(len(episode))
    lo, hi = np.maximum(idx - h, start), np.minimum(idx + h + 1, end)
    csum = np.zeros((len(values) + 1,) + values.shape[1:])
    np.cumsum(values, axis=0, out=csum[1:])
    count = (hi - lo).reshape((-1,) + (1,) * (values.ndim - 1))
    out = np.empty(values.shape)
    for rows in _row_blocks(len(values), int(np.prod(values.shape[1:], dtype=np.int64))):
        out[rows] = (csum[hi[rows]] - csum[lo[rows]]) / count[rows]
    return out


def window_median(
    values: np.ndarray, episode: np.ndarray, window: int, valid: np.ndarray | None = None
) -> np.ndarray:
    """Running median of (N,) or (N, d) ``values`` over a centred window, truncated at demo ends.

    Frames must be sorted by (episode, frame); coordinate-wise for 2-D input; an even window is widened
    by one frame (centred). NaN values are missing: the median is over the finite values of the window
    (NaN where there are none). Frames whose whole window lies inside the demo and is finite take the
    middle order statistic of their window (numpy's partition, or SciPy's 1-D rank filter, one pass per
    column, above ``_RANK_FILTER_ELEMENTS``); the rest (the first and last ``window // 2`` frames of a
    demo, windows with a NaN) sort their window, gathered in chunks with NaN outside the demo. All give
    the same floats (an order statistic is a value of the window).

    ``valid`` (N,) marks the frames that count: the others are missing like NaN values (the result of
    ``np.where(valid[:, None], values, nan)`` without that copy of the values).
    """
    if valid is not None and valid.all():
        valid = None
    if window <= 1:
        if valid is None:
            return values.copy()
        return np.where(valid.reshape((-1,) + (1,) * (values.ndim - 1)), values, np.nan)
    flat = values.reshape(len(values), -1)
    n, d = flat.shape
    h = window // 2
    width = 2 * h + 1
    dtype = np.where(True, flat[:0], np.nan).dtype  # what the NaN padding promotes the values to
    starts, lengths = episode_runs(episode)
    at = np.arange(n) - np.repeat(starts, lengths)  # frame position within its demo
    full = (at >= h) & (at < np.repeat(lengths, lengths) - h)
    usable = np.isfinite(flat).all(axis=1)
    if valid is not None:
        usable &= valid
    missing = np.r_[0, np.cumsum(~usable)]
    idx = np.flatnonzero(full)
    fast = idx[missing[idx + h + 1] == missing[idx - h]]
    out = np.empty((n, d))
    if fast.size and n * d * width > _RANK_FILTER_ELEMENTS:
        from scipy.ndimage import median_filter

        for j in range(d):
            column = np.array(flat[:, j], dtype=dtype)
            column[~np.isfinite(column)] = 0.0  # a NaN corrupts the filter's running order beyond its window
            out[fast, j] = median_filter(column, size=width, mode="nearest")[fast]
    elif fast.size:
        step = max(1, _WINDOW_ELEMENTS // width)
        for j in range(d):
            column = np.array(flat[:, j], dtype=dtype)
            windows = np.lib.stride_tricks.sliding_window_view(column, width)  # row k: frames k .. k + 2h
            for c0 in range(0, fast.size, step):  # chunks of frames bound the partitioned copy
                rows = fast[c0 : c0 + step]
                out[rows, j] = np.partition(windows[rows - h], h, axis=1)[:, h]
    sorted_here = np.ones(n, dtype=bool)
    sorted_here[fast] = False
    slow = np.flatnonzero(sorted_here)
    if slow.size:
        first = np.repeat(starts, lengths)  # each frame's demo bounds: outside them a window is NaN
        stop = first + np.repeat(lengths, lengths)
        offsets = np.arange(-h, h + 1)
        step = max(1, _WINDOW_ELEMENTS // (width * d))
        cols = np.arange(d)[None, :]
        for c0 in range(0, slow.size, step):  # chunks of frames, not single frames
            rows = slow[c0 : c0 + step]
            at_rows = rows[:, None] + offsets[None, :]  # (chunk, width) frames of each window
            outside = (at_rows < first[rows, None]) | (at_rows >= stop[rows, None])
            if valid is not None:
                outside |= ~valid[np.clip(at_rows, 0, n - 1)]
            block = np.empty((len(rows), d, width), dtype=dtype)  # each window contiguous
            np.copyto(block, flat[np.clip(at_rows, 0, n - 1)].transpose(0, 2, 1))
            np.copyto(block, np.nan, where=outside[:, None, :])
            m = np.isfinite(block).sum(axis=2)
            block.sort(axis=2)  # NaN last
            lo, hi = np.maximum(m - 1, 0) // 2, m // 2
            k = np.arange(len(rows))[:, None]
            med = 0.5 * (block[k, cols, lo] + block[k, cols, hi])
            out[rows] = np.where(m > 0, med, np.nan)
    return out.reshape(values.shape)


def loo_spread(
    residual: np.ndarray,
    bin_index: np.ndarray,
    episode: np.ndarray,
    bins: int,
    leave_one_out: bool = True,
    loo_fn: StatsFn = loo_statistics,
) -> tuple[np.ndarray, np.ndarray]:
    """(median r^(-i)[b], MAD^(-i)[b]) of the *other* demos' residuals in the frame's bin (NaN: no support).

    The residuals are per-frame numbers (each frame's own, against its own anchor); their LOO median is the
    1-D LOO median, and MAD^(-i) = 1.4826 median |r_j - median r^(-i)| over the others' frames, which is
    what :func:`pacer_curate.trust.loo_statistics` returns as ``median_residual`` for 1-D values.
    """
    fn = loo_fn if leave_one_out else _pooled
    stats = fn(residual[:, None], bin_index, episode, bins)
    return stats.anchor[:, 0], MAD_SCALE * stats.median_residual


def _pooled(values: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int) -> LooStats:
    return pooled_statistics(values, bin_index, bins)


def _keep_label(anchor: np.ndarray, supported: np.ndarray, label: np.ndarray) -> np.ndarray:
    """``np.where(supported[:, None], np.nan_to_num(anchor), label)``, written into ``anchor``."""
    np.nan_to_num(anchor, copy=False)
    np.copyto(anchor, label, where=~supported[:, None])
    return anchor


def _row_blocks(n: int, d: int) -> list[slice]:
    step = max(1, _WINDOW_ELEMENTS // max(d, 1))
    return [slice(lo, min(lo + step, n)) for lo in range(0, n, step)]


def _step(values: np.ndarray, nxt: np.ndarray, minus: np.ndarray | None = None, lag: int = 1) -> np.ndarray:
    """v[nxt] - v[nxt - lag] (differences at rows ``nxt``) of v = ``values`` (- ``minus``), in blocks of
    rows: the floats of differencing the full v, without forming it."""
    out = np.empty((nxt.size, values.shape[1]))
    for rows in _row_blocks(*out.shape):
        later, earlier = values[nxt[rows]], values[nxt[rows] - lag]
        if minus is not None:
            later -= minus[nxt[rows]]
            earlier -= minus[nxt[rows] - lag]
        np.subtract(later, earlier, out=out[rows])
    return out


def _lagged_rows(episode: np.ndarray, supported: np.ndarray, lag: int) -> np.ndarray:
    """Rows t whose frame t - ``lag`` is of the same demo, both supported (frames sorted by (episode,
    frame)): where :func:`_step` differences are taken."""
    same = (episode[lag:] == episode[:-lag]) & supported[lag:] & supported[:-lag]
    return np.flatnonzero(same) + lag


def _row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.sum(a * b, axis=1)`` in blocks of rows (the same floats, no (N, d) temporary)."""
    out = np.empty(len(a))
    for rows in _row_blocks(*a.shape):
        out[rows] = np.sum(a[rows] * b[rows], axis=1)
    return out


def _row_norms(values: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(values, axis=1)`` in blocks of rows (the same floats, no (N, d) temporary)."""
    out = np.empty(len(values))
    for rows in _row_blocks(*values.shape):
        out[rows] = np.linalg.norm(values[rows], axis=1)
    return out


def state_consensus(
    action: np.ndarray,
    state: np.ndarray,
    bin_index: np.ndarray,
    episode: np.ndarray,
    bins: int,
    action_stats: LooStats,
    *,
    anchor: str = "state",
    align: str = "bin",
    align_window: int = 4,
    align_max_demos: int = 32,
    seed: int = 0,
    gain_scope: str = "global",
    gain_ridge: float = 0.1,
    gain_prior: float = 1.0,
    gain_fit: str = "level",
    gain_lag: int = 1,
    z_window: int = 1,
    pool: str = "residual",
    detrend_window: int = 0,
    pace_window: int = 0,
    baseline_exclude: float = 0.0,
    repair_detrend: bool = True,
    repair_detrend_window: int | None = None,
    leave_one_out: bool = True,
    eps: float = 1e-6,
    tukey_c: float = 4.685,
    loo_fn: StatsFn = loo_statistics,
    jobs: int | None = 1,
) -> Consensus:
    """Anchor, residual and centred z of every frame (frames sorted by (episode, frame)); not in the paper.

    Args:
        action_stats: the LOO (or pooled) statistics of ``action`` per bin (its ``.anchor`` is
            alpha_a^(-i)[b]), as the pipeline already computed them.
        anchor: ``state`` (a_hat = alpha_a^(-i)[b] + G (x - alpha_s^(-i)[b])) or ``phase`` (the paper's
            alpha_a^(-i)[b]; with ``z_window`` > 1 this is temporal pooling alone).
        gain_scope: one global G (``global``) or one per bin shrunk toward it (``per_bin``).
        gain_ridge: ridge of the global G (see :func:`robust_gain`); gain_prior: shrinkage of G_b to G.
        z_window: frames of the pooling window (odd; 1 = per-frame evidence as in the paper).
        pool: ``residual`` (norm of the windowed mean residual vector) or ``median`` (running median of z).
        jobs: processes for the aligned statistics (see :func:`aligned_statistics`; None: every core).
        repair_detrend: whether the repair judges the residual after the demo's own running median over
            ``repair_detrend_window`` frames (None or 0: ``detrend_window``, the trust's detrended
            residual itself) and keeps that median in its ``anchor``. If not, ``anchor`` stays the
            consensus (pace included) and ``repair_z`` is the z of the residual before any detrending.
            The running median counts slip frames too (a slip and the operator's recovery after it move
            it), so the longer its window, the less of a slip's bias the detrended anchor carries; it
            keeps a demo's deliberate departure from the others only where that departure is slow.

    The z of a frame is always judged against the other demos' frames of its bin, computed the same way
    (their own anchors and the same pooling), so the calibration holds whatever the dimension.
    """
    if anchor == "state" and align == "nearest":  # the phase-bin statistics are not read at all
        alpha_a, alpha_s, support = aligned_statistics(
            state,
            action,
            bin_index,
            episode,
            bins,
            align_window,
            leave_one_out,
            align_max_demos,
            seed,
            jobs=jobs,
        )
        supported = support > 0
        _keep_label(alpha_a, supported, action)  # in place: these arrays are ours
        _keep_label(alpha_s, supported, state)
    else:
        support = action_stats.support
        supported = support > 0
        alpha_a = np.where(supported[:, None], np.nan_to_num(action_stats.anchor), action)
        alpha_s = None
    gain = None
    if anchor == "state":
        if alpha_s is None:
            fn = loo_fn if leave_one_out else _pooled
            alpha_s = _keep_label(fn(state, bin_index, episode, bins).anchor, supported, state)
        dx = np.subtract(state, alpha_s, out=alpha_s)  # alpha_s is not needed again: its memory is dx's
        alpha_s = None
        # the supported rows; as views when that is every row (no (N, d) copies, the same floats)
        fit_rows = slice(None) if supported.all() else supported
        if gain_fit == "difference":
            # differences within demos over gain_lag frames: a constant slip bias (and a slow pace) cancels
            # so the fit sees how the command changes as the state error changes, not which frames are biased
            nxt = _lagged_rows(episode, supported, gain_lag)
            # the differences of da = action - alpha_a, formed without an (N, d) da (the same floats)
            steps = _step(dx, nxt, lag=gain_lag), _step(action, nxt, minus=alpha_a, lag=gain_lag)
            g = robust_gain(*steps, ridge=gain_ridge, tukey_c=tukey_c, overwrite_dx=True)
            del steps
        else:
            g = robust_gain(dx[fit_rows], (action - alpha_a)[fit_rows], ridge=gain_ridge, tukey_c=tukey_c)
        if gain_scope == "per_bin":
            da = (action - alpha_a)[fit_rows]
            gain = per_bin_gain(
                dx[fit_rows], da, bin_index[fit_rows], bins, g, prior=gain_prior, tukey_c=tukey_c
            )
            del da
            a_hat = alpha_a + np.einsum("nax,nx->na", gain[bin_index], dx)
        else:
            gain = g
            fit = dx @ g.T
            a_hat = np.add(alpha_a, fit, out=fit)
        del dx
        np.copyto(a_hat, action, where=~supported[:, None])
    else:
        a_hat = alpha_a
    error = action - a_hat
    usable = supported.copy()  # frames that may inform the demo's own slow baselines (pace, detrend)
    if baseline_exclude > 0 and (pace_window > 1 or detrend_window > 1):
        r0 = _row_norms(error)
        med0, mad0 = loo_spread(r0, bin_index, episode, bins, leave_one_out, loo_fn)
        z0 = np.maximum(r0 - np.nan_to_num(med0), 0.0) / (np.nan_to_num(mad0) + eps)
        usable &= ~(z0 > baseline_exclude)  # a first-pass suspect does not set the demo's own baseline
    if pace_window > 1:  # the demo's own local pace: a ~ (1 + rho_t) alpha_a + G dx, rho_t slowly varying
        base = alpha_a
        norm2 = _row_dot(base, base)
        floor = (0.1 * np.median(np.sqrt(norm2[supported]))) ** 2 if supported.any() else 1.0
        ratio = np.where(usable, _row_dot(error, base) / (norm2 + floor + 1e-300), np.nan)
        rho = np.nan_to_num(window_median(ratio, episode, pace_window))
        paced = np.multiply(rho[:, None], base)
        a_hat = _keep_label(np.add(a_hat, paced, out=paced), supported, action)
        np.subtract(action, a_hat, out=error)
        del base, paced
    del alpha_a

    def pooled_z(error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(residual, z) of the frames, judged against the other demos' frames of the bin, pooled."""
        if pool == "residual" and z_window > 1:
            error = window_mean(error, episode, z_window)
        residual = _row_norms(error)
        med, mad = loo_spread(residual, bin_index, episode, bins, leave_one_out, loo_fn)
        ok = supported & np.isfinite(med)
        z = np.where(ok, np.maximum(residual - np.nan_to_num(med), 0.0) / (np.nan_to_num(mad) + eps), 0.0)
        if pool == "median" and z_window > 1:
            z = np.where(ok, window_median(z, episode, z_window), 0.0)
        return residual, z

    # the demo's own slow departure is not a slip: the trust detrends over detrend_window frames; the
    # repair (not in the paper) over its own window, keeping that running median in its anchor, or not at all
    trend = window_median(error, episode, detrend_window, valid=usable) if detrend_window > 1 else None
    repair_window = repair_detrend_window or detrend_window  # None or 0: the trust's window
    repair_z = None
    if repair_detrend and repair_window > 1:
        shared = repair_window == detrend_window  # the repair takes the trust's residual (and its z)
        repair_trend = trend if shared else window_median(error, episode, repair_window, valid=usable)
        assert repair_trend is not None  # shared: repair_window == detrend_window > 1, so the trust detrends
        repair_error = error - np.nan_to_num(repair_trend)
        if not shared:
            repair_z = pooled_z(repair_error)[1]
        a_hat = _keep_label(np.subtract(action, repair_error, out=a_hat), supported, action)  # a_hat is ours
        del repair_error, repair_trend
    elif trend is not None:  # the repair judges and repairs against the consensus alone
        repair_z = pooled_z(error)[1]
    if trend is not None:
        np.subtract(error, np.nan_to_num(trend, copy=False), out=error)
        del trend
    residual, z = pooled_z(error)
    return Consensus(anchor=a_hat, residual=residual, z=z, support=support, gain=gain, repair_z=repair_z)


def consensus_weight(
    z: np.ndarray, support: np.ndarray, tukey_c: float, w_min: float, deadzone: float = 0.0
) -> np.ndarray:
    """w = max(Tukey_c(max(z - deadzone, 0)), w_min) where other demos reach the bin, else 1 (Sec. 3.4; the
    dead zone is not in the paper). The trust uses --z-deadzone, the repair's strength --repair-deadzone."""
    return np.where(support > 0, tukey_weight(np.maximum(z - deadzone, 0.0), tukey_c, w_min), 1.0)


def bin_count(bin_index: np.ndarray, bins: int) -> int:
    """Number of non-empty bins (a helper for reports)."""
    return sum(1 for _ in bin_rows(bin_index, bins))


def uses_consensus(cfg) -> bool:
    """Whether a :class:`~pacer_curate.config.CurationConfig` asks for anything of this module."""
    return (
        cfg.anchor != "phase"
        or cfg.detrend_window > 1
        or cfg.z_window > 1
        or cfg.pace_window > 1
        or cfg.z_deadzone > 0
    )


def curate_consensus(
    work: np.ndarray,
    state: np.ndarray,
    bin_index: np.ndarray,
    episode: np.ndarray,
    stats: LooStats,
    cfg,
    loo_fn: StatsFn = loo_statistics,
    jobs: int | None = 1,
) -> Consensus:
    """The trust stage of the pipeline for the options of this module (frames sorted by (episode, frame)).

    ``stats`` are the pipeline's LOO (or pooled) statistics of ``work`` (the actions, pace-normalised with
    ``residual='pace'``); ``loo_fn`` is the pipeline's exact LOO kernel (the same one, e.g. the Ray
    engine's, serves the states and the residual spreads). Returns the consensus with ``weight`` =
    max(Tukey_c(max(z - z_deadzone, 0)), w_min) (1 where no other demo reaches the bin); its ``anchor`` is
    what the repair of Sec. 3.5 pulls a label toward.
    """
    con = state_consensus(
        work,
        state,
        bin_index,
        episode,
        cfg.bins,
        stats,
        anchor=cfg.anchor,
        align=cfg.align,
        align_window=cfg.align_window,
        align_max_demos=cfg.align_max_demos,
        seed=cfg.seed,
        gain_scope=cfg.gain_scope,
        gain_ridge=cfg.gain_ridge,
        gain_prior=cfg.gain_prior,
        gain_fit=cfg.gain_fit,
        gain_lag=cfg.gain_lag,
        z_window=cfg.z_window,
        pool=cfg.z_pool,
        detrend_window=cfg.detrend_window,
        pace_window=cfg.pace_window,
        baseline_exclude=cfg.baseline_exclude,
        repair_detrend=cfg.repair_detrend,
        repair_detrend_window=cfg.repair_detrend_window,
        leave_one_out=cfg.leave_one_out,
        eps=cfg.eps,
        tukey_c=cfg.tukey_c,
        loo_fn=loo_fn,
        jobs=jobs,
    )
    con.weight = consensus_weight(con.z, con.support, cfg.tukey_c, cfg.w_min, cfg.z_deadzone)
    return con
