"""The fast LOO kernels of pacer_curate.trust equal an obviously-correct per-demo loop bit for bit (Sec. 3.4).

The loop masks demo i out of its bin, takes ``np.median`` of the others' actions, their residual norms with
``np.linalg.norm`` and the median / 1.4826 MAD of those norms. The kernels must give the *same floats*
(np.array_equal), for ties, one-frame demos, bins reached by one or two demos, frames in any order, any
scale, and with the candidate blocks split into many chunks.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pacer_curate import trust
from pacer_curate.stats import MAD_SCALE


def per_demo_reference(action: np.ndarray, bin_index: np.ndarray, episode: np.ndarray):
    """(anchor, median residual, MAD, support) per frame by masking each demo out of each bin in turn."""
    n, d = action.shape
    anchor, med, mad = np.full((n, d), np.nan), np.full(n, np.nan), np.full(n, np.nan)
    support = np.zeros(n, dtype=np.int64)
    for b in np.unique(bin_index):
        in_bin = bin_index == b
        for i in np.unique(episode[in_bin]):
            mine, others = in_bin & (episode == i), in_bin & (episode != i)
            if not others.any():
                continue
            alpha = np.median(action[others], axis=0)
            r = np.linalg.norm(action[others] - alpha, axis=1)
            anchor[mine] = alpha
            med[mine] = np.median(r)
            mad[mine] = MAD_SCALE * np.median(np.abs(r - np.median(r)))
            support[mine] = np.unique(episode[others]).size
    return anchor, med, mad, support


def scalar_reference(residual: np.ndarray, bin_index: np.ndarray, episode: np.ndarray):
    n = residual.size
    med, mad = np.full(n, np.nan), np.full(n, np.nan)
    for b in np.unique(bin_index):
        in_bin = bin_index == b
        for i in np.unique(episode[in_bin]):
            mine, others = in_bin & (episode == i), in_bin & (episode != i)
            if others.any():
                med[mine] = np.median(residual[others])
                mad[mine] = MAD_SCALE * np.median(np.abs(residual[others] - med[mine][0]))
    return med, mad


def assert_stats_equal(stats: trust.LooStats, reference) -> None:
    anchor, med, mad, support = reference
    np.testing.assert_array_equal(stats.support, support)
    assert np.array_equal(stats.anchor, anchor, equal_nan=True)
    assert np.array_equal(stats.median_residual, med, equal_nan=True)
    assert np.array_equal(stats.mad, mad, equal_nan=True)


@st.composite
def binned_demos(draw, max_demos: int = 7, max_len: int = 14):
    """Random demos with random bins (so that some bins hold one or two demos), ties and any frame order."""
    n_demos = draw(st.integers(1, max_demos))
    lengths = draw(st.lists(st.integers(1, max_len), min_size=n_demos, max_size=n_demos))
    d = draw(st.integers(1, 5))
    bins = draw(st.integers(1, 6))
    kind = draw(st.sampled_from(["normal", "integers", "rounded", "outliers"]))
    scale = draw(st.sampled_from([1e-6, 1.0, 1e4]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = sum(lengths)
    episode = np.repeat(rng.permutation(100)[:n_demos], lengths)
    if kind == "normal":
        action = rng.normal(size=(n, d))
    elif kind == "integers":  # many exact ties, medians of even counts land between ties
        action = rng.integers(-2, 3, size=(n, d)).astype(np.float64)
    elif kind == "rounded":
        action = np.round(rng.normal(size=(n, d)), 1)
    else:
        action = rng.normal(size=(n, d)) + (rng.random((n, 1)) < 0.2) * 6.0
    bin_index = rng.integers(0, bins, n)
    perm = rng.permutation(n)
    return action[perm] * scale, bin_index[perm], episode[perm], bins


@settings(max_examples=150, deadline=None)
@given(binned_demos())
def test_loo_statistics_equal_the_per_demo_loop_exactly(data):
    action, bin_index, episode, bins = data
    assert_stats_equal(
        trust.loo_statistics(action, bin_index, episode, bins), per_demo_reference(action, bin_index, episode)
    )


@settings(max_examples=60, deadline=None)
@given(binned_demos(max_demos=9, max_len=20), st.integers(1, 40))
def test_multi_chunk_path_gives_the_same_floats(data, chunk):
    action, bin_index, episode, bins = data
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(trust, "_CHUNK_ELEMENTS", chunk)  # a handful of candidate pairs per block
        stats = trust.loo_statistics(action, bin_index, episode, bins)
    assert_stats_equal(stats, per_demo_reference(action, bin_index, episode))


@settings(max_examples=60, deadline=None)
@given(binned_demos())
def test_loo_medians_and_spreads_are_the_building_blocks(data):
    action, bin_index, episode, bins = data
    anchor, med, mad, support = per_demo_reference(action, bin_index, episode)
    median, count = trust.loo_medians(action, bin_index, episode, bins)
    assert np.array_equal(median, anchor, equal_nan=True)
    np.testing.assert_array_equal(count, support)
    spread = trust.loo_residual_spread(action, median, bin_index, episode, bins)
    assert np.array_equal(spread[0], med, equal_nan=True)
    assert np.array_equal(spread[1], mad, equal_nan=True)


@settings(max_examples=60, deadline=None)
@given(binned_demos())
def test_loo_spread_of_a_per_frame_scalar(data):
    action, bin_index, episode, bins = data
    residual = action[:, 0]  # signed, with ties
    median, mad = trust.loo_spread(residual, bin_index, episode, bins)
    ref_med, ref_mad = scalar_reference(residual, bin_index, episode)
    assert np.array_equal(median, ref_med, equal_nan=True)
    assert np.array_equal(mad, ref_mad, equal_nan=True)


@pytest.mark.parametrize("frames_per_demo", [1, 3, 40])
def test_large_bins_match_and_touch_few_frames_exactly(monkeypatch, frames_per_demo):
    """Bins of 120 demos: exact, and only a small share of the D x n residuals is ever formed."""
    rng = np.random.default_rng(frames_per_demo)
    n_demos, d = 120, 9
    episode = np.repeat(np.arange(n_demos), frames_per_demo * 4)
    bin_index = np.tile(np.repeat(np.arange(4), frames_per_demo), n_demos)
    action = rng.normal(size=(episode.size, d)) + bin_index[:, None]
    action[rng.random(episode.size) < 0.1] += 5.0
    formed = []
    select = trust._select_pair

    def counting(ranges, ids, *args):
        formed.append(sum(int((stop - start).sum()) for start, stop in ranges))
        return select(ranges, ids, *args)

    monkeypatch.setattr(trust, "_select_pair", counting)
    stats = trust.loo_statistics(action, bin_index, episode, 4)
    assert_stats_equal(stats, per_demo_reference(action, bin_index, episode))
    all_pairs = 4 * n_demos * (episode.size // 4)  # demos x frames summed over bins
    assert sum(formed) < 0.25 * all_pairs


def test_a_bin_reached_by_one_demo_has_no_support():
    action = np.array([[0.0], [1.0], [2.0], [5.0]])
    stats = trust.loo_statistics(action, np.array([0, 0, 1, 1]), np.array([7, 7, 7, 8]), 2)
    np.testing.assert_array_equal(stats.support, [0, 0, 1, 1])
    assert np.isnan(stats.anchor[:2]).all() and np.isnan(stats.mad[:2]).all()
    np.testing.assert_array_equal(stats.anchor[2:, 0], [5.0, 2.0])  # each sees only the other's frame
    np.testing.assert_array_equal(stats.median_residual[2:], [0.0, 0.0])


def test_residual_spread_rejects_anchors_that_vary_within_a_demo():
    action = np.arange(8.0).reshape(4, 2)
    anchor = action.copy()  # differs frame to frame within demo 0
    with pytest.raises(ValueError, match="same for every frame"):
        trust.loo_residual_spread(action, anchor, np.zeros(4, dtype=int), np.array([0, 0, 1, 1]), 1)
