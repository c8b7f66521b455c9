"""PACER's behaviour on synthetic demos with known pace variability and planted biased segments."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import kendalltau

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.metrics import detection_metrics
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos


@pytest.fixture(scope="module", params=[(2, "paper"), (6, "centred"), (14, "centred")], ids=str)
def planted(request):
    dim, z_score = request.param
    demos = make_demos(n_demos=10, dim=dim, seed=7)
    return demos, curate(demos.state, demos.action, demos.episode_index, CurationConfig(z_score=z_score))


def test_planted_frames_get_low_trust_and_clean_frames_keep_it(planted):
    demos, res = planted
    assert np.median(res.weight[demos.corrupted]) < 0.2
    assert np.mean(res.weight[demos.corrupted] < 0.2) >= 0.7  # measured 0.73-0.92 over the three settings
    assert np.median(res.weight[~demos.corrupted]) > 0.5
    assert detection_metrics(res.weight, demos.corrupted)["auroc"] > 0.85


def test_repaired_planted_labels_are_closer_to_the_clean_command(planted):
    demos, res = planted
    m = demos.corrupted
    raw_error = np.linalg.norm(demos.action[m] - demos.clean_action[m], axis=1).mean()
    repaired_error = np.linalg.norm(res.target[m] - demos.clean_action[m], axis=1).mean()
    assert repaired_error < 0.7 * raw_error  # at least 30% closer


def test_repair_changes_clean_frames_little(planted):
    demos, res = planted
    m = ~demos.corrupted
    change = np.linalg.norm(res.target[m] - demos.action[m], axis=1)
    assert np.median(change) / np.median(np.linalg.norm(demos.action[m], axis=1)) < 0.05


def test_paper_z_score_flags_more_inliers_as_the_action_dimension_grows():
    """The paper's z = r/MAD grows with d_a for inliers: documented, and the reason for the warning."""
    clean_low = []
    for dim in (2, 14):
        demos = make_demos(n_demos=8, dim=dim, seed=3)
        res = curate(
            demos.state,
            demos.action,
            demos.episode_index,
            CurationConfig.from_preset("paper", phase=PhaseConfig(method="time")),
        )
        clean_low.append(np.mean(res.weight[~demos.corrupted] < 0.5))
    assert clean_low[1] > clean_low[0]


@pytest.fixture(scope="module")
def clean_varied_pace():
    return make_demos(n_demos=8, dim=3, segments_per_demo=(0, 0), warp=0.6, frames=(120, 300), seed=11)


def test_learned_phase_is_monotone_in_time_per_demo(clean_varied_pace):
    demos = clean_varied_pace
    res = curate(demos.state, demos.action, demos.episode_index, CurationConfig())
    for e in np.unique(demos.episode_index):
        rows = demos.episode_index == e
        assert kendalltau(res.phase[rows], demos.frame_index[rows]).statistic >= 0.95
    assert res.phase.min() >= 0.0 and res.phase.max() <= 1.0


def test_learned_phase_aligns_the_same_point_across_paces_better_than_time(clean_varied_pace):
    demos = clean_varied_pace
    learned = curate(demos.state, demos.action, demos.episode_index, CurationConfig()).phase
    timed = curate(
        demos.state, demos.action, demos.episode_index, CurationConfig(phase=PhaseConfig(method="time"))
    ).phase
    spread = {"learned": [], "time": []}
    for s_star in np.linspace(0.1, 0.9, 9):  # the same geometric point: the frame nearest true progress s*
        picks = [
            np.flatnonzero(demos.episode_index == e)[
                np.argmin(np.abs(demos.progress[demos.episode_index == e] - s_star))
            ]
            for e in np.unique(demos.episode_index)
        ]
        spread["learned"].append(np.std(learned[picks]))
        spread["time"].append(np.std(timed[picks]))
    assert np.mean(spread["learned"]) < 0.5 * np.mean(spread["time"])


def test_global_phase_keeps_early_stops_below_one_and_per_demo_stretches_them():
    demos = make_demos(n_demos=6, dim=2, segments_per_demo=(0, 0), seed=5)
    keep = demos.frame_index < np.where(demos.episode_index == 0, 80, 10_000)  # demo 0 stops early
    args = (demos.state[keep], demos.action[keep], demos.episode_index[keep])
    global_phase = curate(*args, CurationConfig()).phase
    per_demo = curate(*args, CurationConfig(phase=PhaseConfig(normalise="per_demo"))).phase
    first = demos.episode_index[keep] == 0
    assert global_phase[first].max() < 0.7
    assert per_demo[first].max() == pytest.approx(1.0)


def test_same_input_and_seed_give_bit_identical_outputs():
    demos = make_demos(n_demos=5, dim=4, seed=2)
    runs = [curate(demos.state, demos.action, demos.episode_index, CurationConfig(seed=4)) for _ in range(2)]
    for key in ("phase", "weight", "target", "z"):
        np.testing.assert_array_equal(getattr(runs[0], key), getattr(runs[1], key))
    assert runs[0].ribbon_table().equals(runs[1].ribbon_table())
