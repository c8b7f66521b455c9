"""The vectorised engine equals a slow, per-frame transcription of Sec. 3.4-3.5 on random data."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.phase import phase_rate
from pacer_curate.pipeline import curate


def reference_curation(state, action, episode, bins, cfg: CurationConfig, tangent: str, phase=None):
    """Per frame: collect the other demos' frames of the same bin and apply the paper's formulas.

    Also covers the options around them: ``residual="pace"`` (actions per unit of phase, ``phase`` given),
    ``leave_one_out=False`` (the bin's frames, own demo included), ``no_support="widen"`` (the nearest bins
    that other demos reach) and the EMA of step 5 (``kappa > 0``), each written out frame by frame.
    """
    n, d = action.shape
    pace = np.ones(n)
    if cfg.residual == "pace":
        rate = phase_rate(phase, episode)
        pace = rate / np.median(rate)
    action = action / pace[:, None]
    weight, target, anchor_of = np.ones(n), action.copy(), action.copy()
    # ribbon over all demos, for tangents and beta_a
    alpha_a = np.full((cfg.bins, d), np.nan)
    alpha_s = np.full((cfg.bins, state.shape[1]), np.nan)
    beta_a = np.full(cfg.bins, np.nan)
    for b in range(cfg.bins):
        rows = [k for k in range(n) if bins[k] == b]
        if rows:
            alpha_a[b] = np.median(action[rows], axis=0)
            alpha_s[b] = np.median(state[rows], axis=0)
            beta_a[b] = np.median([np.linalg.norm(action[k]) for k in rows])

    def unit_tangent(medians, b):
        filled = [k for k in range(cfg.bins) if not np.isnan(medians[k, 0])]
        if len(filled) < 2:
            return np.zeros(medians.shape[1])
        j = filled.index(b)
        if j == 0:
            diff = (medians[filled[1]] - medians[filled[0]]) / (filled[1] - filled[0])
        elif j == len(filled) - 1:
            diff = (medians[filled[-1]] - medians[filled[-2]]) / (filled[-1] - filled[-2])
        else:  # np.gradient's second-order formula on a non-uniform grid
            h1, h2 = b - filled[j - 1], filled[j + 1] - b
            diff = (
                h1**2 * medians[filled[j + 1]] - h2**2 * medians[filled[j - 1]] + (h2**2 - h1**2) * medians[b]
            ) / (h1 * h2 * (h1 + h2))
        norm = np.linalg.norm(diff)
        return diff / norm if norm > 1e-12 else np.zeros_like(diff)

    for k in range(n):
        if cfg.leave_one_out:
            others = [j for j in range(n) if bins[j] == bins[k] and episode[j] != episode[k]]
        else:
            others = [j for j in range(n) if bins[j] == bins[k]]
        if not others and cfg.no_support == "widen":
            gap = min(abs(bins[j] - bins[k]) for j in range(n) if episode[j] != episode[k])
            others = [j for j in range(n) if episode[j] != episode[k] and abs(bins[j] - bins[k]) == gap]
        if not others:
            continue  # documented: no evidence, w = 1 and the label is kept
        anchor = np.median(action[others], axis=0)
        r_others = np.array([np.linalg.norm(action[j] - anchor) for j in others])
        mad = 1.4826 * np.median(np.abs(r_others - np.median(r_others)))
        r = np.linalg.norm(action[k] - anchor)
        z = (
            r / (mad + cfg.eps)
            if cfg.z_score == "paper"
            else max(r - np.median(r_others), 0) / (mad + cfg.eps)
        )
        w = max((1 - (z / cfg.tukey_c) ** 2) ** 2 if z <= cfg.tukey_c else 0.0, cfg.w_min)
        weight[k] = w
        anchor_of[k] = anchor
    for k in range(n):
        w, b = weight[k], bins[k]
        gamma = 1 - cfg.lambda_debias * (1 - w)
        y1 = gamma * action[k] + (1 - gamma) * anchor_of[k]
        t = unit_tangent(alpha_s if tangent == "state" else alpha_a, b)
        rho = cfg.rho_0 * (1 - w) if tangent == "state" else 0.0
        par = np.dot(y1, t) * t
        y2 = par + (1 - rho) * (y1 - par)
        eta = cfg.eta_0 * (1 - w)
        norm2 = np.linalg.norm(y2)
        s = (1 - eta) * norm2 + eta * beta_a[b]
        target[k] = s * y2 / norm2 if norm2 > 0 else y2
    target *= pace[:, None]
    if cfg.kappa > 0:  # step 5, one frame after the other
        smooth = target.copy()
        for k in range(1, n):
            if episode[k] == episode[k - 1]:
                kappa_t = cfg.kappa * (1 - weight[k]) * (1 - weight[k - 1])
                smooth[k] = (1 - kappa_t) * target[k] + kappa_t * smooth[k - 1]
        target = smooth
    return weight, target


@st.composite
def demo_sets(draw):
    n_demos = draw(st.integers(2, 5))
    lengths = [draw(st.integers(1, 30)) for _ in range(n_demos)]
    d_x = draw(st.integers(1, 14))
    same = draw(st.booleans())
    d_a = d_x if same else draw(st.integers(1, 14))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    n = sum(lengths)
    state = np.cumsum(rng.normal(size=(n, d_x)), axis=0)
    action = rng.normal(size=(n, d_a)) + (rng.random((n, 1)) < 0.1) * 5.0
    episode = np.repeat(np.arange(n_demos), lengths)
    options = dict(
        bins=draw(st.integers(1, 12)),
        z_score=draw(st.sampled_from(["paper", "centred"])),
        residual=draw(st.sampled_from(["raw", "pace"])),
        kappa=draw(st.sampled_from([0.0, 0.6])),
        leave_one_out=draw(st.booleans()),
        no_support=draw(st.sampled_from(["keep", "widen"])),
    )
    return state, action, episode, options


@settings(max_examples=60, deadline=None)
@given(demo_sets())
def test_loo_weights_and_targets_match_per_frame_reference(data):
    state, action, episode, options = data
    cfg = CurationConfig.from_preset("paper", **options, phase=dict(method="time"))
    res = curate(state, action, episode, cfg)
    weight, target = reference_curation(state, action, episode, res.bin, cfg, res.tangent[-1], res.phase)
    np.testing.assert_allclose(res.weight, weight, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.target, target, rtol=1e-9, atol=1e-9)
    assert res.weight.min() >= cfg.w_min and res.weight.max() <= 1.0


def test_frames_in_any_order_give_the_same_per_frame_result():
    rng = np.random.default_rng(3)
    episode = np.repeat(np.arange(4), 25)
    frame = np.tile(np.arange(25), 4)
    state = np.cumsum(rng.normal(size=(100, 3)), axis=0)
    action = rng.normal(size=(100, 3))
    cfg = CurationConfig(bins=8, phase=PhaseConfig(method="time"))
    ref = curate(state, action, episode, cfg, frame_index=frame)
    perm = rng.permutation(100)
    shuffled = curate(state[perm], action[perm], episode[perm], cfg, frame_index=frame[perm])
    np.testing.assert_array_equal(shuffled.weight, ref.weight[perm])
    np.testing.assert_array_equal(shuffled.target, ref.target[perm])
