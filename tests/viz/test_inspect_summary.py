"""Per-episode diagnostics shared by `inspect` and `report`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pacer_curate.viz.data import CuratedDataset
from pacer_curate.viz.summary import downweighted_segments, phase_quality


def _dataset(weights: list[float], lengths: list[int]) -> CuratedDataset:
    n = len(weights)
    episode = np.repeat(np.arange(len(lengths)), lengths)
    frame_index = np.concatenate([np.arange(k) for k in lengths])
    return CuratedDataset(
        root=Path("."),
        fps=10.0,
        episode=episode,
        frame_index=frame_index,
        timestamp=frame_index / 10.0,
        task_index=np.zeros(n, np.int64),
        phase=np.linspace(0, 1, n),
        weight=np.asarray(weights),
        raw_action=np.zeros((n, 1)),
        target=np.zeros((n, 1)),
        action_names=["0"],
    )


def _segments_by_loop(ds: CuratedDataset, threshold: float) -> set[tuple]:
    out = set()
    for ep in np.unique(ds.episode):
        rows = np.flatnonzero(ds.episode == ep)
        k = 0
        while k < len(rows):
            if ds.weight[rows[k]] < threshold:
                j = k
                while j + 1 < len(rows) and ds.weight[rows[j + 1]] < threshold:
                    j += 1
                seg = rows[k : j + 1]
                out.add(
                    (
                        int(ep),
                        k,
                        j,
                        round(float(ds.weight[seg].mean()), 9),
                        round(float(ds.phase[seg].max()), 9),
                    )
                )
                k = j + 1
            else:
                k += 1
    return out


@settings(max_examples=60, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 8), min_size=1, max_size=5),
    data=st.data(),
    threshold=st.sampled_from([0.3, 0.5, 0.9]),
)
def test_segments_are_the_runs_of_low_trust_within_each_episode(lengths, data, threshold):
    weights = data.draw(
        st.lists(st.sampled_from([0.1, 0.4, 0.6, 1.0]), min_size=sum(lengths), max_size=sum(lengths))
    )
    ds = _dataset(weights, lengths)
    frame = downweighted_segments(ds, threshold)
    got = {
        (r.episode, r.start_frame, r.end_frame, round(r.mean_weight, 9), round(r.phase_hi, 9))
        for r in frame.itertuples()
    }
    assert got == _segments_by_loop(ds, threshold)
    assert len(frame) == len(got)


def test_segments_are_sorted_by_summed_trust_deficit():
    ds = _dataset([0.4, 1.0, 0.1, 0.1, 1.0, 0.45], [6])
    frame = downweighted_segments(ds, 0.5)
    assert list(frame["start_frame"]) == [2, 0, 5]
    assert isinstance(frame, pd.DataFrame) and frame["severity"].is_monotonic_decreasing


QUALITY = {
    "verdict": "non-monotone",
    "warning": "phase: median Kendall tau 0.41 against time; use --phase-method aligned",
    "kendall_tau": {"0": 0.9, "1": 0.1, "2": None, "3": float("nan"), "4": 0.5},
}


def test_phase_quality_per_group_lists_the_lowest_tau_first():
    record = {"phase_quality": {"0": QUALITY, "-1": {"verdict": "ok", "kendall_tau": [0.99, 0.97]}}}
    task, pooled = phase_quality(record, worst=2)
    assert (task.group, task.verdict, task.warning) == ("task 0", "non-monotone", QUALITY["warning"])
    assert task.worst == [(1, 0.1), (4, 0.5)]  # None and NaN are no measurement: left out
    assert task.median_tau == pytest.approx(0.5)  # no kendall_tau_median: the median of the finite taus
    assert task.line() == (
        "task 0: verdict non-monotone; median Kendall tau 0.50; lowest: episode 1 0.10, episode 4 0.50"
    )
    assert (pooled.group, pooled.worst) == ("pooled", [(1, 0.97), (0, 0.99)])  # a list: position = episode


def test_phase_quality_accepts_a_flat_record():
    (flat,) = phase_quality({"phase_quality": QUALITY | {"kendall_tau_median": 0.41}})
    assert flat.group == "all" and flat.median_tau == 0.41 and flat.worst[0] == (1, 0.1)


@pytest.mark.parametrize(
    "record",
    [
        {},
        {"phase_quality": None},
        {"phase_quality": "ok"},
        {"phase_quality": [1, 2]},
        {"phase_quality": {"0": 5}},
    ],
)
def test_phase_quality_absent_or_unreadable_shows_nothing(record):
    assert phase_quality(record) == []


def test_phase_quality_with_no_tau_still_gives_the_verdict():
    (only,) = phase_quality({"phase_quality": {"1": {"verdict": "compressed", "kendall_tau": "n/a"}}})
    assert only.line() == "task 1: verdict compressed"


def test_rerun_summary_text_has_the_phase_quality_only_when_recorded(tmp_path):
    from _viz_utils import read_rrd, write_curated_fixture

    from pacer_curate.viz import paths as P
    from pacer_curate.viz.inspect import log_curation

    texts = []
    for name, extra in (("plain", None), ("quality", {"phase_quality": {"0": QUALITY}})):
        fx = write_curated_fixture(tmp_path / name, lengths=(20, 25), curation=extra)
        entities, _ = read_rrd(log_curation(fx.root, save=tmp_path / f"{name}.rrd"))
        texts.append(entities[P.SUMMARY_TEXT].static["TextDocument:text"][0][0])
    plain, quality = texts
    assert "Phase quality" not in plain
    assert "## Phase quality" in quality
    assert "* task 0: verdict non-monotone; median Kendall tau 0.50; lowest: episode 1 0.10" in quality
    assert f"  * {QUALITY['warning']}" in quality
