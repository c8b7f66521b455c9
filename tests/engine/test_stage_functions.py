"""One unit test per stage function, each on a hand-sized input whose answer is worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from pacer_curate.config import CurationConfig
from pacer_curate.phase import normalise_scores, phase_rate, sample_pairs, time_phase
from pacer_curate.repair import choose_tangent, ema_smooth, pseudo_labels
from pacer_curate.ribbon import assign_bins, compute_ribbon, state_speed, unit_tangents
from pacer_curate.stats import MAD_SCALE, bin_rows, episode_runs, residual_spread
from pacer_curate.trust import loo_statistics, pooled_statistics, robust_z, tukey_weight, widen_support

EPISODE = np.array([0, 0, 0, 1, 1, 2])


def test_episode_runs_gives_start_and_length_of_each_demo():
    starts, lengths = episode_runs(EPISODE)
    assert starts.tolist() == [0, 3, 5] and lengths.tolist() == [3, 2, 1]


def test_bin_rows_visits_only_non_empty_bins_with_their_frames():
    assert [(b, rows.tolist()) for b, rows in bin_rows(np.array([2, 0, 2, 0]), 4)] == [
        (0, [1, 3]),
        (2, [0, 2]),
    ]


def test_residual_spread_is_median_and_scaled_mad():
    med, mad = residual_spread(np.array([1.0, 2.0, 3.0, 10.0]))
    assert med == 2.5 and mad == pytest.approx(MAD_SCALE * 1.0)


def test_time_phase_normalises_each_demo_and_a_horizon_keeps_early_stops_below_one():
    np.testing.assert_allclose(time_phase(EPISODE), [0, 0.5, 1, 0, 1, 0])
    np.testing.assert_allclose(time_phase(EPISODE, horizon=5), [0, 0.25, 0.5, 0, 0.25, 0])


def test_normalise_scores_global_and_per_demo():
    score = np.array([0.0, 1.0, 2.0, 2.0, 4.0, 3.0])
    np.testing.assert_allclose(normalise_scores(score, EPISODE, "global"), score / 4)
    np.testing.assert_allclose(normalise_scores(score, EPISODE, "per_demo"), [0, 0.5, 1, 0, 1, 0])


def test_sample_pairs_stay_within_a_demo_and_are_ordered_in_time(rng):
    early, late = sample_pairs(EPISODE, 500, rng)
    assert (EPISODE[early] == EPISODE[late]).all() and (early < late).all()
    assert set(EPISODE[early].tolist()) == {0, 1}  # the one-frame demo has no pair


def test_phase_rate_is_floored_and_positive():
    rate = phase_rate(time_phase(np.repeat([0, 1], 20)), np.repeat([0, 1], 20))
    assert (rate > 0).all()
    np.testing.assert_allclose(rate, 1 / 19)


def test_assign_bins_puts_tau_one_in_the_last_bin():
    assert assign_bins(np.array([0.0, 0.24, 0.25, 0.99, 1.0]), 4).tolist() == [0, 0, 1, 3, 3]


def test_state_speed_is_the_norm_of_the_central_difference_within_demos():
    state = np.array([[0.0, 0], [3, 4], [6, 8], [0, 0], [0, 1], [7, 7]])
    np.testing.assert_allclose(state_speed(state, EPISODE), [5, 5, 5, 1, 1, 0])


def test_unit_tangents_skip_empty_bins():
    medians = np.array([[0.0, 0], [np.nan, np.nan], [2, 0]])
    np.testing.assert_allclose(unit_tangents(medians), [[1, 0], [0, 0], [1, 0]])


def test_unit_tangents_of_a_cyclic_phase_wrap_around_the_seam():
    """Medians on a circle, one bin per 45 degrees: with a cyclic phase every bin's tangent is the circle's
    (first and last bins included); without it the first and last get one-sided differences."""
    angle = np.arange(8) * np.pi / 4
    medians = np.column_stack([np.cos(angle), np.sin(angle)])
    exact = np.column_stack([-np.sin(angle), np.cos(angle)])
    np.testing.assert_allclose(unit_tangents(medians, cyclic=True), exact, atol=1e-12)
    linear = unit_tangents(medians)
    np.testing.assert_allclose(linear[1:-1], exact[1:-1], atol=1e-12)
    assert np.degrees(np.arccos(np.clip(np.sum(linear[0] * exact[0]), -1, 1))) > 20  # off by 22.5 degrees
    with_gap = medians.copy()
    with_gap[7] = np.nan  # an empty last bin: the seam is crossed from bin 6 to bin 0
    wrapped = unit_tangents(with_gap, cyclic=True)
    assert np.all(wrapped[7] == 0) and np.sum(wrapped[0] * exact[0]) > 0.95


def test_compute_ribbon_medians_magnitudes_and_mad():
    action = np.array([[1.0], [3.0], [2.0], [10.0]])
    state = np.zeros((4, 1))
    rib = compute_ribbon(state, action, np.ones(4), np.zeros(4, dtype=int), np.array([0, 1, 2, 3]), 2)
    assert rib.alpha_a[0, 0] == 2.5 and rib.beta_a[0] == 2.5 and rib.n_demos.tolist() == [4, 0]
    assert rib.mad[0] == pytest.approx(MAD_SCALE * 0.5) and np.isnan(rib.mad[1])  # r = 1.5, .5, .5, 7.5


def test_loo_statistics_exclude_the_frames_own_demo():
    action = np.array([[0.0], [1.0], [5.0], [9.0]])
    stats = loo_statistics(action, np.zeros(4, dtype=int), np.array([0, 0, 1, 2]), 1)
    np.testing.assert_allclose(stats.anchor[:, 0], [7.0, 7.0, 1.0, 1.0])  # medians of the other demos
    assert stats.support.tolist() == [2, 2, 2, 2]


def test_pooled_statistics_let_a_demo_vote_for_itself():
    action = np.array([[0.0], [1.0], [5.0], [9.0]])
    stats = pooled_statistics(action, np.zeros(4, dtype=int), 1)
    np.testing.assert_allclose(stats.anchor[:, 0], 3.0)


def test_widen_support_uses_the_nearest_bin_other_demos_reach():
    action = np.array([[0.0], [2.0], [4.0], [100.0]])
    bins, episode = np.array([0, 1, 1, 3]), np.array([0, 1, 2, 0])
    stats = loo_statistics(action, bins, episode, 4)
    assert stats.support[0] == 0 and stats.support[3] == 0
    widen_support(action, bins, episode, stats)
    assert stats.anchor[0, 0] == 3.0 and stats.support[0] == 2  # bin 1 of demos 1 and 2
    assert stats.anchor[3, 0] == 3.0


def test_robust_z_paper_and_centred():
    r, med, mad = np.array([3.0, 1.0]), np.array([2.0, 2.0]), np.array([1.0, 1.0])
    np.testing.assert_allclose(robust_z(r, med, mad, 0.0, "paper"), [3.0, 1.0])
    np.testing.assert_allclose(robust_z(r, med, mad, 0.0, "centred"), [1.0, 0.0])


def test_tukey_weight_is_one_at_zero_zero_past_c_and_floored():
    np.testing.assert_allclose(tukey_weight(np.array([0.0, 2.0, 5.0]), 4.0, 0.1), [1.0, 0.5625, 0.1])


def test_pseudo_labels_keep_trusted_labels_and_pull_distrusted_ones_to_the_anchor():
    action, anchor = np.array([[2.0, 2.0], [2.0, 2.0]]), np.array([[1.0, 0.0], [1.0, 0.0]])
    direction = np.array([[1.0, 0.0], [1.0, 0.0]])
    y = pseudo_labels(
        action, anchor, np.array([1.0, 0.0]), direction, np.array([1.0, 1.0]),
        lambda_debias=1.0, rho_0=0.0, eta_0=0.0, state_tangent=True,
    )  # fmt: skip
    np.testing.assert_allclose(y, [[2.0, 2.0], [1.0, 0.0]])
    y = pseudo_labels(
        action, anchor, np.array([0.0, 0.0]), direction, np.array([1.0, 1.0]),
        lambda_debias=0.0, rho_0=1.0, eta_0=0.0, state_tangent=True,
    )  # fmt: skip
    np.testing.assert_allclose(y, [[2.0, 0.0], [2.0, 0.0]])  # sideways component removed


def test_ema_smooth_only_mixes_consecutive_low_trust_frames_within_a_demo():
    target = np.array([[0.0], [1.0], [2.0], [10.0]])
    out = ema_smooth(target, np.array([0.0, 0.0, 1.0, 0.0]), np.array([0, 0, 0, 1]), 0.5)
    np.testing.assert_allclose(out[:, 0], [0.0, 0.5, 2.0, 10.0])


def test_choose_tangent_picks_the_state_tangent_for_velocity_actions():
    state = np.cumsum(np.ones((10, 2)), axis=0)
    assert choose_tangent(state, np.ones((10, 2)), np.zeros(10, dtype=int), "auto") == "state"
    assert choose_tangent(state, -np.ones((10, 2)), np.zeros(10, dtype=int), "auto") == "action"
    assert choose_tangent(state, np.ones((10, 3)), np.zeros(10, dtype=int), "auto") == "action"


def test_config_refuses_a_degenerate_value_naming_the_option():
    with pytest.raises(ValueError, match=r"--phase-pairs 0 is out of range"):
        CurationConfig(phase=dict(pairs_per_step=0))


def test_ribbon_table_is_what_pandas_to_parquet_stored():
    """meta/pacer/ribbon.parquet was written through pandas; the pyarrow table keeps its columns, types and
    nulls (a bin no frame reaches is NaN in memory, null on disk), without importing pandas to write it."""
    import pandas as pd
    import pyarrow as pa

    rng = np.random.default_rng(0)
    state, action = rng.normal(size=(40, 3)), rng.normal(size=(40, 2))
    episode = np.repeat([0, 1], 20)
    bin_index = np.tile(np.arange(20), 2) // 4  # bins 5 and 6 stay empty
    ribbon = compute_ribbon(state, action, state_speed(state, episode), bin_index, episode, 7)
    assert np.isnan(ribbon.alpha_a[6]).all()
    b = np.arange(ribbon.bins)
    frame = pd.DataFrame(
        {
            "group": np.full(ribbon.bins, 3, dtype=np.int64),
            "bin": b,
            "phase_lo": b / ribbon.bins,
            "phase_hi": (b + 1) / ribbon.bins,
            "count": ribbon.count,
            "n_demos": ribbon.n_demos,
            **{
                k: list(v) if v.ndim == 2 else v
                for k in ("alpha_a", "beta_a", "alpha_s", "beta_s", "t_a", "t_s", "mad")
                for v in [getattr(ribbon, k)]
            },
        }
    )
    expected = pa.Table.from_pandas(frame, preserve_index=False).replace_schema_metadata(None)
    table = ribbon.to_table(3)
    assert table.equals(expected)
    assert table.column("alpha_a").combine_chunks().flatten().null_count == 4  # 2 empty bins x 2 dims
