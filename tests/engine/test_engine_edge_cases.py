"""Edge cases get a clear error or a documented behaviour, never NaN."""

from __future__ import annotations

import numpy as np
import pytest

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.pipeline import curate

FAST = CurationConfig(phase=PhaseConfig(steps=20, pairs_per_step=64))


def _finite(res) -> None:
    for key in ("phase", "weight", "target", "residual", "z"):
        assert np.all(np.isfinite(getattr(res, key))), key


def _demos(lengths, d=2, seed=0):
    rng = np.random.default_rng(seed)
    n = sum(lengths)
    return (
        rng.normal(size=(n, d)).cumsum(0),
        rng.normal(size=(n, d)),
        np.repeat(np.arange(len(lengths)), lengths),
    )


def test_one_demo_only_is_a_clear_error():
    state, action, episode = _demos([20])
    with pytest.raises(ValueError, match="only 1 demonstration.*>= 2"):
        curate(state, action, episode, FAST)


def test_one_task_with_one_demo_is_a_clear_error_that_suggests_pooling():
    state, action, episode = _demos([20, 20, 20])
    with pytest.raises(ValueError, match="task 1 has only 1 demonstration.*pool"):
        curate(state, action, episode, FAST, group=np.repeat([0, 0, 1], 20))


@pytest.mark.parametrize("short", [1, 2])
def test_demos_of_length_one_or_two_are_curated_without_nan(short):
    state, action, episode = _demos([30, short, 25])
    res = curate(state, action, episode, FAST)
    _finite(res)


def test_only_one_frame_demos_cannot_learn_a_phase_but_time_works():
    state, action, episode = _demos([1, 1, 1])
    with pytest.raises(ValueError, match="at least 2 frames.*'time'"):
        curate(state, action, episode, FAST)
    _finite(curate(state, action, episode, CurationConfig(phase=PhaseConfig(method="time"))))


def test_constant_actions_have_zero_mad_and_full_trust():
    state, _, episode = _demos([20, 30, 25])
    action = np.ones((75, 3))
    res = curate(state, action, episode, FAST)
    _finite(res)
    np.testing.assert_array_equal(res.weight, 1.0)
    np.testing.assert_allclose(res.target, action)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("key", ["state", "action"])
def test_non_finite_input_is_a_clear_error(bad, key):
    state, action, episode = _demos([10, 10])
    {"state": state, "action": action}[key][4, 1] = bad
    with pytest.raises(ValueError, match=f"{key} has NaN/inf values \\(first at frame 4\\)"):
        curate(state, action, episode, FAST)


def test_mismatched_lengths_are_a_clear_error():
    state, action, episode = _demos([10, 10])
    with pytest.raises(ValueError, match="action has 19 frames but episode_index has 20"):
        curate(state, action[:-1], episode, FAST)


def test_empty_bins_are_nan_in_the_ribbon_only():
    state, action, episode = _demos([6, 7, 5])
    res = curate(state, action, episode, CurationConfig(bins=96, phase=PhaseConfig(method="time")))
    _finite(res)
    ribbon = res.ribbons[-1]
    assert (ribbon.count == 0).any() and np.isnan(ribbon.alpha_a[ribbon.count == 0]).all()


def test_frames_no_other_demo_reaches_keep_their_label_by_default():
    state, action, episode = _demos([40, 23])
    phase_cfg = PhaseConfig(method="time")
    # align='bin': a frame's support is the other demos in its own bin (nearest alignment searches a window)
    res = curate(state, action, episode, CurationConfig(bins=200, align="bin", phase=phase_cfg))
    alone = res.support == 0
    assert alone.any()
    np.testing.assert_array_equal(res.weight[alone], 1.0)
    np.testing.assert_allclose(res.target[alone], action[alone])
    widened = curate(
        state, action, episode, CurationConfig(bins=200, align="bin", phase=phase_cfg, no_support="widen")
    )
    assert (widened.support > 0).all()
    _finite(widened)


def test_invalid_hyperparameters_are_rejected():
    with pytest.raises(ValueError, match=r"--w-min 2.0 is out of range: must be in \[0, 1\] \(w_min\)"):
        CurationConfig(w_min=2.0)
    with pytest.raises(ValueError, match="--z-score 'robust' is not allowed: must be one of paper, centred"):
        CurationConfig(z_score="robust")


def test_without_leave_one_out_a_demo_votes_for_itself_and_hides_its_own_slip():
    """The ablation switch: with two demos, a slip in one is half of the pooled consensus at its phase."""
    rng = np.random.default_rng(0)
    episode = np.repeat([0, 1], 60)
    state = np.tile(np.linspace(0, 1, 60), 2)[:, None]
    action = 1.0 + 0.01 * rng.normal(size=(120, 1))
    action[20:40] += 0.5  # demo 0 slips over a third of its length
    cfg = dict(bins=6, z_score="centred", phase=PhaseConfig(method="time"))
    loo = curate(state, action, episode, CurationConfig.from_preset("paper", **cfg))
    pooled = curate(state, action, episode, CurationConfig.from_preset("paper", leave_one_out=False, **cfg))
    assert loo.weight[20:40].max() < 0.1 and pooled.weight[20:40].mean() > 0.9
    _finite(pooled)


def test_time_phase_over_a_common_horizon_leaves_early_stopping_demos_below_one():
    from pacer_curate.phase import time_phase

    episode = np.repeat([0, 1], [10, 4])
    tau = time_phase(episode, horizon=10)
    np.testing.assert_allclose(tau[:10], np.arange(10) / 9)
    np.testing.assert_allclose(tau[10:], np.arange(4) / 9)  # the 4-frame demo ends at 3/9, not 1
    np.testing.assert_allclose(time_phase(episode)[10:], np.arange(4) / 3)
    assert time_phase(np.zeros(12, dtype=int), horizon=10).max() == 1.0  # clipped past the horizon
    with pytest.raises(ValueError, match="horizon"):
        CurationConfig(phase=PhaseConfig(method="time", horizon=1))
