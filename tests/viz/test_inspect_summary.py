"""Per-episode diagnostics shared by `inspect` and `report`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from pacer_curate.viz.data import CuratedDataset
from pacer_curate.viz.summary import downweighted_segments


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
