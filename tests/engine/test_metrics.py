"""metrics.auroc (hand-written: importing sklearn.metrics costs ~1.3 s a run) is sklearn's roc_auc_score."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from pacer_curate.metrics import auroc, detection_metrics, label_change, label_distance


@pytest.mark.parametrize("levels", [2, 3, 10, 1000, None])
def test_auroc_is_roc_auc_score_on_random_data_with_ties(rng, levels):
    for _ in range(60):
        n = int(rng.integers(2, 2000))
        truth = rng.random(n) < rng.uniform(0.02, 0.98)
        if truth.all() or not truth.any():
            truth[0] = not truth[0]
        score = rng.normal(size=n) + truth * rng.uniform(-1, 2)
        if levels is not None:  # many ties
            score = np.round(score * levels / 4) / levels
        assert auroc(truth, score) == pytest.approx(roc_auc_score(truth, score), abs=1e-12, rel=0)


@pytest.mark.parametrize(
    "truth, score",
    [
        ([0, 1], [0.1, 0.9]),  # perfect
        ([1, 0], [0.1, 0.9]),  # perfectly wrong
        ([0, 1, 0, 1], [0.5, 0.5, 0.5, 0.5]),  # all tied
        ([0, 0, 0, 1], [0.3, 0.3, 0.2, 0.3]),  # one positive, tied with negatives
        ([True, False, False], [-0.0, 0.0, 1.0]),  # -0.0 and 0.0 are one value
        ([0, 1, 1, 0, 1], [1e300, -1e300, 5e-324, 0.0, 1e300]),
        ([0, 1] * 50, np.arange(100, dtype=np.float32) % 7),
    ],
)
def test_auroc_edge_cases_are_roc_auc_scores(truth, score):
    assert auroc(np.array(truth), np.array(score)) == pytest.approx(
        roc_auc_score(truth, score), abs=1e-12, rel=0
    )


def test_auroc_refuses_what_roc_auc_score_refuses():
    for truth, score in (([0, 1], [np.nan, 0.2]), ([0, 1], [np.inf, 0.2]), ([0, 1], [0.1, -np.inf])):
        with pytest.raises(ValueError):
            roc_auc_score(truth, score)
        with pytest.raises(ValueError):
            auroc(np.array(truth), np.array(score))


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.UndefinedMetricWarning")
def test_auroc_of_one_class_is_nan_as_roc_auc_scores():
    for truth in ([1, 1, 1], [0, 0]):
        score = np.linspace(0, 1, len(truth))
        assert np.isnan(roc_auc_score(truth, score)) and np.isnan(auroc(np.array(truth), score))


def test_detection_metrics_auroc_is_sklearns_and_nan_for_one_class(rng):
    weight = rng.random(500).round(2)
    corrupted = rng.random(500) < 0.2
    d = detection_metrics(weight, corrupted)
    assert d["auroc"] == pytest.approx(roc_auc_score(corrupted, 1.0 - weight), abs=1e-12, rel=0)
    assert np.isnan(detection_metrics(weight, np.zeros(500, bool))["auroc"])


def test_label_change_is_relative_to_the_mean_speed_and_splits_off_the_trusted_frames():
    action = np.tile([2.0, 0.0], (10, 1))  # mean ||a|| = 2
    target = action.copy()
    target[3] += [0.0, 1.0]  # moved by 1 = 50% of the mean speed, a distrusted frame
    target[7] += [0.01, 0.0]  # moved by 0.5% of it, a trusted one
    weight = np.ones(10)
    weight[3] = 0.2
    change, scale = label_distance(action, target)
    assert scale == 2.0 and change[3] == 1.0
    out = label_change(change, scale, weight, trusted=0.9, moved=0.01)
    assert out["label_change"] == pytest.approx((1.0 + 0.01) / 10 / 2.0)
    assert out["label_change_trusted"] == pytest.approx(0.01 / 9 / 2.0)
    assert out["frac_labels_moved"] == pytest.approx(0.1)  # frame 7 stays under 1% of the speed


def test_label_change_without_trusted_frames_or_motion():
    action = np.ones((4, 3))
    change, scale = label_distance(action, action + 1.0)
    assert label_change(change, scale, np.zeros(4), 0.9, 0.01)["label_change_trusted"] is None
    zero = np.zeros((4, 3))
    assert label_change(*label_distance(zero, zero), np.ones(4), 0.9, 0.01) == {
        "label_change": 0.0,
        "label_change_trusted": 0.0,
        "frac_labels_moved": 0.0,
    }
