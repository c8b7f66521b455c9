"""Stage 1: a state-only task phase tau in [0, 1] (paper Sec. 3.2, Algorithm 1 PHASEESTIMATE).

All functions take frames sorted by (episode, frame) so that each episode is one contiguous run.
"""

from __future__ import annotations

import numpy as np

from pacer_curate.config import PhaseConfig, PhaseNorm
from pacer_curate.stats import episode_runs


def time_phase(episode: np.ndarray, horizon: int | None = None) -> np.ndarray:
    """Normalised frame index of every frame: t / (T_i - 1) per demo (0 for a one-frame demo), or
    min(t / (horizon - 1), 1) with a common ``horizon``, which leaves early-stopping demos below 1."""
    starts, lengths = episode_runs(episode)
    position = np.arange(episode.size) - np.repeat(starts, lengths)
    if horizon is not None:
        return np.minimum(position / max(horizon - 1, 1), 1.0)
    return position / np.maximum(np.repeat(lengths, lengths) - 1, 1)


def normalise_scores(score: np.ndarray, episode: np.ndarray, how: PhaseNorm) -> np.ndarray:
    """Map scores g_psi(x) to [0, 1]: one min-max over all frames (``global``) or per demo (``per_demo``).

    ``global`` keeps partial progress: a demo that stops early ends below 1. A constant score maps to 0.
    """
    if how == "global":
        lo, hi = score.min(), score.max()
        return (score - lo) / (hi - lo) if hi > lo else np.zeros_like(score)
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


def learned_phase(
    state: np.ndarray, episode: np.ndarray, config: PhaseConfig, seed: int, progress: bool = False
) -> np.ndarray:
    """Train the scorer g_psi with the pairwise logistic ranking loss and return tau in [0, 1].

    L_rank = mean over sampled pairs t > t' of log(1 + exp(m - (g(x_t) - g(x_t')))) (Sec. 3.2), on states
    standardised per dimension; Adam; everything seeded.
    """
    import torch  # lazy: only the learned phase needs torch
    from tqdm.auto import tqdm

    x = np.asarray(state, dtype=np.float32)
    mean, std = x.mean(axis=0), x.std(axis=0)
    x = (x - mean) / np.where(std > 1e-12, std, 1.0)
    rng = np.random.default_rng(seed)
    early, late = sample_pairs(episode, config.steps * config.pairs_per_step, rng)

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        scorer = torch.nn.Sequential(
            torch.nn.Linear(x.shape[1], config.hidden),
            torch.nn.SiLU(),
            torch.nn.Linear(config.hidden, config.hidden),
            torch.nn.SiLU(),
            torch.nn.Linear(config.hidden, 1),
        )
    optimiser = torch.optim.Adam(scorer.parameters(), lr=config.lr)
    xt = torch.from_numpy(x)
    e_all = torch.from_numpy(early).view(config.steps, -1)
    l_all = torch.from_numpy(late).view(config.steps, -1)
    threads = torch.get_num_threads()
    torch.set_num_threads(
        1
    )  # a tiny MLP: threads only add overhead, and results stay thread-count independent
    try:
        for step in tqdm(range(config.steps), desc="phase (ranking loss)", disable=not progress, leave=False):
            g = scorer(xt[torch.cat([l_all[step], e_all[step]])]).squeeze(-1)
            g_late, g_early = g.chunk(2)
            loss = torch.nn.functional.softplus(config.margin - (g_late - g_early)).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        with torch.no_grad():
            score = scorer(xt).squeeze(-1).double().numpy()
    finally:
        torch.set_num_threads(threads)
    return normalise_scores(score, episode, config.normalise)


def estimate_phase(
    state: np.ndarray, episode: np.ndarray, config: PhaseConfig, seed: int, progress: bool = False
) -> np.ndarray:
    """PHASEESTIMATE of Algorithm 1: the learned ranking phase, or normalised time (``method='time'``)."""
    if config.method == "time":
        return time_phase(episode, config.horizon)
    return learned_phase(state, episode, config, seed, progress)


def phase_rate(phase: np.ndarray, episode: np.ndarray, window: int = 9) -> np.ndarray:
    """Local d tau / dt per frame (central differences, moving average over ``window`` frames).

    Used by the pace-normalised residual. Rates are floored at 10% of the median positive rate, so that
    pauses and phase noise do not blow up the per-unit-phase action.
    """
    starts, lengths = episode_runs(episode)
    rate = np.zeros_like(phase, dtype=np.float64)
    kernel = np.ones(window) / window
    for s, n in zip(starts, lengths, strict=True):  # a loop over demos, not frames
        if n < 2:
            continue
        d = np.gradient(phase[s : s + n])
        pad = np.pad(d, window // 2, mode="edge")
        rate[s : s + n] = np.convolve(pad, kernel, mode="valid")[:n]
    positive = rate[rate > 0]
    floor = 0.1 * float(np.median(positive)) if positive.size else 1.0
    return np.maximum(rate, floor)
