"""The phase-quality report: measured for every run, with a verdict and a warning naming the fix."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import kendalltau

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.phase_quality import kendall_tau, phase_quality, state_geometry, without_support
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos
from pacer_curate.synthetic_tasks import (
    make_gait_demos,
    make_loop_demos,
    make_offset_demos,
    make_return_home_demos,
)

LEARNED = PhaseConfig(method="learned", steps=60, pairs_per_step=512)  # the paper's phase, forced, short


def _run(demos, phase: PhaseConfig, bins: int = 48):
    cfg = CurationConfig(bins=bins, phase=phase)
    return curate(demos.state, demos.action, demos.episode_index, cfg, frame_index=demos.frame_index)


def test_kendall_tau_is_scipys_tau_b_per_episode(rng):
    episode = np.repeat([3, 5, 9], [40, 1, 25])
    values = np.round(rng.normal(size=66), 1)  # with ties
    tau = kendall_tau(values, episode)
    assert tau[0] == pytest.approx(kendalltau(np.arange(40), values[:40]).statistic)
    assert np.isnan(tau[1])
    assert tau[2] == pytest.approx(kendalltau(np.arange(25), values[41:]).statistic)
    assert kendall_tau(np.r_[np.arange(5.0), -np.arange(5.0)], np.repeat([0, 1], 5)).tolist() == [1.0, -1.0]
    assert kendall_tau(np.zeros(4), np.zeros(4, dtype=int)).tolist() == [0.0]


def test_frames_without_leave_one_out_support_are_those_in_bins_no_other_demo_reaches():
    episode = np.array([0, 0, 0, 1, 1, 2])
    bins = np.array([0, 1, 2, 1, 3, 1])
    np.testing.assert_array_equal(without_support(bins, episode, 4), [1, 0, 1, 0, 1, 0])


def test_state_geometry_finds_seams_revisits_and_periodicity():
    sets = {
        "plain": make_demos(n_demos=5, dim=3, frames=(80, 120), seed=0),
        "home": make_return_home_demos(n_demos=5, frames=(80, 120), seed=0),
        "loop": make_loop_demos(n_demos=5, frames=(80, 120), seed=0),
        "gait": make_gait_demos(n_demos=5, frames=(150, 200), seed=0),
    }
    seen = {}
    for name, d in sets.items():
        report = phase_quality(
            d.progress, d.episode_index, 24, state_geometry(d.state, d.episode_index), method="truth"
        )
        seen[name] = (
            report["seam"]["detected"],
            report["revisits"]["detected"],
            report["periodic"]["detected"],
        )
    assert seen == {
        "plain": (False, False, False),
        "home": (True, True, False),
        "loop": (True, False, False),
        "gait": (False, True, True),
    }


def test_state_geometry_in_blocks_of_demos_gives_the_floats_of_one_block(monkeypatch, rng):
    from pacer_curate import phase_quality

    episode = np.repeat(np.arange(7), [50, 3, 120, 1, 80, 40, 9])
    state = rng.normal(size=(len(episode), 3)).cumsum(axis=0)
    whole = state_geometry(state, episode)
    monkeypatch.setattr(phase_quality, "GEOMETRY_ELEMENTS", 200)  # several demos per block, or one
    blocked = state_geometry(state, episode)
    assert all(np.array_equal(whole[k], blocked[k], equal_nan=True) for k in whole)


def test_every_run_reports_a_json_serialisable_phase_quality_per_group():
    demos = make_demos(n_demos=6, dim=2, frames=(50, 70), seed=1)
    group = (demos.episode_index >= 3).astype(int)
    cfg = CurationConfig(bins=16, phase=PhaseConfig(method="time"))
    res = curate(
        demos.state, demos.action, demos.episode_index, cfg, group=group, frame_index=demos.frame_index
    )
    assert set(res.phase_quality) == {0, 1}
    report = res.phase_quality[1]
    json.dumps(report, allow_nan=False)
    assert set(report["kendall_tau"]) == {"3", "4", "5"}  # the episode indices, as strings
    assert report["method"] == "time" and report["verdict"] == "ok" and report["warning"] is None
    for key in (
        "phase_range",
        "bin_span",
        "bin_coverage",
        "frac_without_support",
        "seam",
        "revisits",
        "fields",
    ):
        assert key in report, key
    assert report["kendall_tau_median"] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("make", "problem"),
    [(make_return_home_demos, "a seam"), (make_loop_demos, "a seam")],
    ids=["return-home", "loop"],
)
def test_forcing_the_paper_phase_on_revisiting_demos_warns_naming_the_problem_and_the_fix(make, problem):
    demos = make(n_demos=6, frames=(100, 150), seed=1)
    res = _run(demos, LEARNED)
    report = res.phase_quality[-1]
    assert report["method"] == "learned" and report["verdict"] != "ok"
    phase_warnings = [w for w in res.warnings if "phase:" in w]
    assert len(phase_warnings) == 1
    assert problem in phase_warnings[0] and "--phase-method aligned" in phase_warnings[0]


def test_forcing_the_paper_phase_on_a_gait_warns_that_the_state_is_periodic():
    demos = make_gait_demos(n_demos=6, frames=(150, 220), seed=1)
    report = _run(demos, LEARNED).phase_quality[-1]
    assert report["verdict"] == "periodic" and report["kendall_tau_median"] < 0.9
    assert "periodic" in report["warning"] and "--phase-method cyclic" in report["warning"]


def test_a_global_min_max_squeezed_by_per_demo_offsets_is_reported_as_compressed():
    demos = make_offset_demos(n_demos=8, dim=26, frames=(100, 150), seed=1)
    report = _run(demos, LEARNED).phase_quality[-1]
    assert report["verdict"] == "compressed" and report["kendall_tau_median"] > 0.95
    assert "--phase-normalise per_demo" in report["warning"]


def test_a_good_paper_phase_is_ok_and_quiet():
    demos = make_demos(n_demos=6, dim=3, frames=(60, 90), seed=3)
    cfg = CurationConfig.from_preset("paper", bins=16, phase={"steps": 60, "pairs_per_step": 512})
    res = curate(demos.state, demos.action, demos.episode_index, cfg)
    report = res.phase_quality[-1]
    assert report["verdict"] == "ok" and report["method"] == "learned" and report["requested"] == "learned"
    assert not any("phase:" in w for w in res.warnings)


def test_a_cyclic_phase_on_a_task_that_does_not_cycle_is_not_ok():
    demos = make_demos(n_demos=6, dim=3, frames=(60, 90), seed=3)
    report = _run(demos, PhaseConfig(method="cyclic"), bins=16).phase_quality[-1]
    assert report["verdict"] != "ok" and "--phase-method aligned" in report["warning"]
