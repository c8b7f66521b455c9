"""The consensus beyond the paper (pacer_curate.consensus): exactness against slow references, and the
properties the default must have (clean data stays trusted, slips are down-weighted as whole segments)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.consensus import (
    aligned_statistics,
    robust_gain,
    state_consensus,
    window_mean,
    window_median,
)
from pacer_curate.pipeline import curate
from pacer_curate.ribbon import assign_bins
from pacer_curate.stats import MAD_SCALE
from pacer_curate.synthetic import make_demos
from pacer_curate.trust import loo_statistics

TIME = PhaseConfig(method="time")


def _random_demos(rng: np.random.Generator, n_demos: int = 4, d_x: int = 3, d_a: int = 2, bins: int = 5):
    lengths = rng.integers(6, 11, n_demos)
    episode = np.repeat(np.arange(n_demos), lengths)
    phase = np.concatenate([np.linspace(0, 1, n) for n in lengths])
    state = rng.normal(size=(len(episode), d_x))
    action = rng.normal(size=(len(episode), d_a))
    return state, action, episode, assign_bins(phase, bins), bins


def _slow_state_anchor(state, action, episode, bin_index, gain, eps):
    """Per-frame loops: LOO medians of the other demos' frames in the bin, a_hat, r, centred z."""
    n = len(episode)
    anchor = np.zeros_like(action)
    for i in range(n):
        others = (bin_index == bin_index[i]) & (episode != episode[i])
        alpha_a = np.median(action[others], axis=0)
        alpha_s = np.median(state[others], axis=0)
        anchor[i] = alpha_a + gain @ (state[i] - alpha_s)
    residual = np.linalg.norm(action - anchor, axis=1)
    z = np.zeros(n)
    for i in range(n):
        others = (bin_index == bin_index[i]) & (episode != episode[i])
        med = np.median(residual[others])
        mad = MAD_SCALE * np.median(np.abs(residual[others] - med))
        z[i] = max(residual[i] - med, 0.0) / (mad + eps)
    return anchor, residual, z


def test_state_conditioned_anchor_equals_a_slow_per_frame_reference(rng: np.random.Generator) -> None:
    state, action, episode, bin_index, bins = _random_demos(rng)
    stats = loo_statistics(action, bin_index, episode, bins)
    assert (stats.support > 0).all()
    con = state_consensus(action, state, bin_index, episode, bins, stats, anchor="state", eps=1e-6)
    anchor, residual, z = _slow_state_anchor(state, action, episode, bin_index, con.gain, 1e-6)
    np.testing.assert_allclose(con.anchor, anchor, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(con.residual, residual, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(con.z, z, rtol=1e-9, atol=1e-9)


def test_robust_gain_recovers_a_linear_map_despite_gross_outliers(rng: np.random.Generator) -> None:
    true = np.array([[-2.0, 0.5, 0.0], [0.3, -1.5, 1.0]])
    dx = rng.normal(size=(2000, 3)) * np.array([1.0, 0.1, 3.0])  # very different scales per dimension
    da = dx @ true.T + 0.01 * rng.normal(size=(2000, 2))
    bad = rng.random(2000) < 0.2
    da[bad] += rng.normal(0, 5.0, size=(bad.sum(), 2))
    np.testing.assert_allclose(robust_gain(dx, da, ridge=0.0), true, atol=0.02)
    # the unit-weight least-squares fit is bent by the outliers: the IRLS is what makes it robust
    ls = np.linalg.lstsq(dx, da, rcond=None)[0].T
    assert np.abs(ls - true).max() > 0.05


def test_ridge_shrinks_directions_the_demos_do_not_vary_in(rng: np.random.Generator) -> None:
    dx = rng.normal(size=(500, 2)) * np.array([1.0, 1e-9])  # no variation along the second dimension
    da = dx[:, :1] * -2.0 + 0.01 * rng.normal(size=(500, 1))
    g = robust_gain(dx, da, ridge=0.1)
    assert np.isfinite(g).all()
    assert g[0, 0] == pytest.approx(-2.0 / 1.1, rel=0.05)  # ridge 0.1 of the mean eigenvalue


def test_windowed_mean_and_median_match_per_frame_loops(rng: np.random.Generator) -> None:
    episode = np.repeat([0, 1, 2], [7, 3, 12])
    values = rng.normal(size=(len(episode), 2))
    for window in (1, 3, 5):
        mean, med = window_mean(values, episode, window), window_median(values, episode, window)
        for t in range(len(episode)):
            rows = [u for u in range(t - window // 2, t + window // 2 + 1) if 0 <= u < len(episode)]
            rows = [u for u in rows if episode[u] == episode[t]]
            np.testing.assert_allclose(mean[t], values[rows].mean(axis=0), atol=1e-12)
            np.testing.assert_allclose(med[t], np.median(values[rows], axis=0), atol=1e-12)


@pytest.mark.parametrize("inner", ["partition", "rank_filter"])
@pytest.mark.parametrize("window", [2, 9, 41])
def test_windowed_median_is_exact_on_long_demos_with_missing_values(
    rng: np.random.Generator, window, inner, monkeypatch
) -> None:
    """Interior frames go through numpy's partition (small inputs) or SciPy's rank filter (large ones),
    demo ends and NaN windows through the sort: the same floats."""
    from pacer_curate import consensus

    monkeypatch.setattr(consensus, "_RANK_FILTER_ELEMENTS", 10**12 if inner == "partition" else 0)
    monkeypatch.setattr(consensus, "_WINDOW_ELEMENTS", 2000)  # several chunks of frames
    episode = np.repeat(np.arange(4), [150, 30, 3, 90])
    values = rng.normal(size=(len(episode), 3))
    values[rng.random(values.shape) < 0.01] = np.nan
    med = window_median(values, episode, window)
    h = window // 2
    for t in range(len(episode)):
        rows = [u for u in range(t - h, t + h + 1) if 0 <= u < len(episode) and episode[u] == episode[t]]
        for j in range(3):
            finite = values[rows, j][np.isfinite(values[rows, j])]
            expected = np.median(finite) if finite.size else np.nan
            np.testing.assert_array_equal(med[t, j], expected)


def _aligned(d, **kw):
    bins = 12
    phase = d.frame_index / np.maximum(np.bincount(d.episode_index)[d.episode_index] - 1, 1)
    bin_index = assign_bins(phase, bins)
    return aligned_statistics(d.state, d.action, bin_index, d.episode_index, bins, 2, **kw)


def test_nearest_alignment_in_chunks_equals_one_block() -> None:
    d = make_demos(n_demos=7, dim=3, frames=(40, 60), seed=5)
    whole = _aligned(d)
    chunked = _aligned(d, block=50)  # a few queries per chunk
    for a, b in zip(whole, chunked, strict=True):
        np.testing.assert_array_equal(a, b)


def test_nearest_alignment_gives_the_same_floats_in_any_number_of_processes(monkeypatch) -> None:
    from pacer_curate import consensus

    monkeypatch.setattr(consensus, "_FORK_PAIRS", 0)  # fork even for this small set
    d = make_demos(n_demos=9, dim=3, frames=(40, 60), seed=6)
    one = _aligned(d, max_demos=4, jobs=1)
    for jobs in (2, 3, None):
        for a, b in zip(one, _aligned(d, max_demos=4, jobs=jobs), strict=True):
            np.testing.assert_array_equal(a, b)


def test_alignment_stays_in_a_daemonic_process_such_as_a_pool_worker(monkeypatch) -> None:
    import multiprocessing
    from types import SimpleNamespace

    from pacer_curate.consensus import resolve_jobs

    assert resolve_jobs(3) == 3
    monkeypatch.setattr(multiprocessing, "current_process", lambda: SimpleNamespace(daemon=True))
    assert resolve_jobs(3) == 1


def test_a_failing_alignment_process_is_reported_in_one_line(monkeypatch, capfd) -> None:
    from pacer_curate import consensus

    d = make_demos(n_demos=5, dim=3, frames=(30, 40), seed=6)
    align = consensus._AlignContext.align_bin

    def fails_on_the_last_bin(self, b: int) -> None:  # the last bins go to the forked worker
        if b == 11:
            raise MemoryError("out of memory")
        align(self, b)

    monkeypatch.setattr(consensus._AlignContext, "align_bin", fails_on_the_last_bin)
    monkeypatch.setattr(consensus, "_FORK_PAIRS", 0)
    with pytest.raises(RuntimeError, match=r"worker process failed \(MemoryError: out of memory\); rerun wi"):
        _aligned(d, jobs=2)
    assert "Traceback" not in capfd.readouterr().err  # the worker leaves the report to the parent
    with pytest.raises(ValueError, match="jobs must be at least 1"):
        _aligned(d, jobs=0)


def test_nearest_alignment_votes_with_a_seeded_subset_of_the_other_demos() -> None:
    d = make_demos(n_demos=9, dim=3, frames=(40, 60), seed=5)
    exact = _aligned(d, max_demos=8)  # every other demo votes
    assert exact[2].max() == 8
    np.testing.assert_array_equal(_aligned(d, max_demos=20)[0], exact[0])  # a cap above the count is exact
    sub = _aligned(d, max_demos=3, seed=1)
    assert set(np.unique(sub[2])) <= {3, 4}  # 4 demos drawn per bin: 3 votes for their own frames, 4 else
    np.testing.assert_array_equal(_aligned(d, max_demos=3, seed=1)[0], sub[0])  # same seed, same draw
    assert not np.array_equal(_aligned(d, max_demos=3, seed=2)[0], sub[0])
    # four votes estimate the same median: closer to it than the actions are
    assert np.nanmedian(np.abs(sub[0] - exact[0])) < 0.5 * np.nanmedian(np.abs(exact[0] - d.action))


# ------------------------------------------------------------------------------ properties of the default


@pytest.mark.parametrize("dim", [2, 7, 14, 26])
def test_default_keeps_clean_demos_trusted_whatever_the_dimension(dim: int, seed: int) -> None:
    """Do no harm: without slips, >= 95% of frames keep w >= 0.9 (the paper's z: 30-75% below 0.5)."""
    d = make_demos(n_demos=10, dim=dim, segments_per_demo=(0, 0), seed=seed)
    res = curate(
        d.state,
        d.action,
        d.episode_index,
        CurationConfig(phase=TIME),
        frame_index=d.frame_index,
    )
    assert np.mean(res.weight >= 0.9) >= 0.95
    change = np.linalg.norm(res.target - d.action, axis=1) / np.median(np.linalg.norm(d.action, axis=1))
    # labels nearly kept: the repair follows z from 0 (--repair-deadzone 0), so the median frame moves by
    # < 0.1% of a typical speed, the mean by < 3% and < 15% of frames by more than 10% (14-26-D: 4-12%).
    # Since the repair judges the residual before the detrending (2026-12-17), a clean demo's slow departure
    # from the consensus counts as evidence for it: at 14-26-D the mean rose from 1.2-2.2% to 2.2-2.7% and
    # the share moved by > 10% from 3-9% to 10-12% (seed 0); the bounds were 2.5% and 10% before.
    # With the repair's own 121-frame detrending (2026-12-24) it is 0.8-2.5% and 1-11%.
    assert np.median(change) < 1e-3 and np.mean(change) < 0.03 and np.mean(change > 0.1) < 0.15
    paper = curate(d.state, d.action, d.episode_index, CurationConfig.from_preset("paper", phase=TIME))
    assert np.mean(paper.weight >= 0.9) < 0.8  # the property is the new default's, not the paper's
    paper_change = np.linalg.norm(paper.target - d.action, axis=1).mean()
    assert paper_change > 3 * np.linalg.norm(res.target - d.action, axis=1).mean()


def test_default_does_not_flag_real_like_recordings(seed: int) -> None:
    """Return-home arm demos (few, 6-D) and many-demo 26-D teleop with per-demo offsets: <= 15% w < 0.5."""
    from recipes.regimes.simulator import return_home_demos, teleop_demos

    for state, action, episode in (return_home_demos(4, 6, seed), teleop_demos(30, 26, seed)):
        for cfg in (CurationConfig(phase=TIME), CurationConfig()):  # the time phase and the default phase
            w = curate(state, action, episode, cfg).weight
            assert np.mean(w < 0.5) <= 0.15


def test_default_keeps_clean_real_like_labels_where_a_repair_against_the_consensus_moves_them(
    seed: int,
) -> None:
    """Demos that differ on purpose (docs/method.md): on clean real-like recordings whose demos differ in
    posture, reach target or amplitude, a repair that judges against the other demos alone
    (``--no-repair-detrend``, the default from 2026-12-17 to 2026-12-24) moves labels away from the
    operator's noise-free command, toward them (seed 0: 1.6x the recorded labels' error on the return-home
    velocities, 1.9x on the teleop targets, which are compared as a - x); the default's repair, which
    detrends each demo's residual over its own 121 frames first, keeps them (1.07x and 1.01x)."""
    from recipes.regimes.simulator import return_home_demos, teleop_demos

    for state, action, episode, command in (
        return_home_demos(4, 6, seed, with_command=True),
        teleop_demos(30, 26, seed, with_command=True),
    ):
        raw = np.linalg.norm(action - command, axis=1).mean()
        default, consensus = (
            np.linalg.norm(curate(state, action, episode, cfg).target - command, axis=1).mean() / raw
            for cfg in (CurationConfig(phase=TIME), CurationConfig(phase=TIME, repair_detrend=False))
        )
        assert default <= 1.1
        assert consensus > 1.2


def _planted(seed: int, magnitude: float):
    """Clean demos with one 10-frame biased segment and one isolated single-frame spike (actions only)."""
    d = make_demos(n_demos=10, dim=3, segments_per_demo=(0, 0), seed=seed)
    action = d.action.copy()
    speed = np.median(np.linalg.norm(d.action, axis=1))
    seg = np.flatnonzero(d.episode_index == 2)[80:90]
    spike = np.flatnonzero(d.episode_index == 5)[100]
    direction = np.array([1.0, -1.0, 0.5]) / 1.5
    action[seg] += magnitude * speed * direction
    action[spike] += 2.0 * magnitude * speed * direction
    return d, action, seg, spike


def test_temporal_pooling_downweights_a_slip_as_a_whole_and_ignores_an_isolated_frame(seed: int) -> None:
    d, action, seg, spike = _planted(seed, magnitude=0.5)
    pooled = curate(
        d.state, action, d.episode_index, CurationConfig.from_preset("recovery", phase=TIME)
    ).weight
    assert np.all(pooled[seg] < 0.5)  # the whole segment, edges included
    assert pooled[spike] >= 0.9  # a single odd frame is not a slip
    per_frame = curate(
        d.state, action, d.episode_index, CurationConfig.from_preset("recovery", phase=TIME, z_window=1)
    ).weight
    assert per_frame[spike] < 0.5  # without pooling the isolated frame is flagged
    # and the weights along the segment do not swing from frame to frame
    assert np.max(np.abs(np.diff(pooled[seg]))) < 0.5


def test_repair_follows_the_evidence_below_the_dead_zone_and_leaves_the_trust_alone(seed: int) -> None:
    """--repair-deadzone 0 (the default) repairs mild slips further than the trust's dead zone would, with
    the same weights and clean labels almost unchanged; setting it to --z-deadzone (with --repair-detrend
    and --repair-detrend-window 0, so that the repair judges the trust's z) gives back the strength
    w_r = w (labels of trusted frames exactly as recorded). Both judge the trust's z, so that the dead
    zone is the only difference."""
    d = make_demos(n_demos=10, dim=3, seed=seed, magnitude=0.2)  # slips of 0.2x the speed: z ~ 1-4
    kw = dict(frame_index=d.frame_index)
    cfg = CurationConfig(phase=TIME, repair_detrend=True, repair_detrend_window=0)
    new = curate(d.state, d.action, d.episode_index, cfg, **kw)
    old = curate(d.state, d.action, d.episode_index, dataclasses.replace(cfg, repair_deadzone=2.0), **kw)
    np.testing.assert_array_equal(new.weight, old.weight)  # the trust is not the repair's business
    slip, speed = d.corrupted, np.linalg.norm(d.action, axis=1).mean()
    err_new = np.linalg.norm(new.target - d.clean_action, axis=1)
    err_old = np.linalg.norm(old.target - d.clean_action, axis=1)
    assert err_new[slip].mean() < 0.9 * err_old[slip].mean()
    assert err_new[~slip].mean() < err_old[~slip].mean() + 0.01 * speed
    untouched = new.repair_z == 0  # no evidence, no repair
    np.testing.assert_allclose(new.target[untouched], d.action[untouched], rtol=0, atol=1e-15)
    kept = old.weight == 1.0
    np.testing.assert_allclose(old.target[kept], d.action[kept], rtol=0, atol=1e-15)
    assert np.abs(new.target[kept] - d.action[kept]).max() > 1e-3 * speed  # the default moves some a little


def test_the_repair_detrends_over_its_own_window_and_the_trust_over_its_41_frames(seed: int) -> None:
    """--repair-detrend-window 121 (the default since 2026-12-24; not in the paper): the labels are those
    of a curation whose trust and repair both detrend over 121 frames (the same floats) and the weights
    those of the trust's 41; a 30-frame slip, which a 41-frame running median half takes in, is repaired
    further than with the trust's residual (--repair-detrend-window 0, the default before 2026-12-17) and
    about as far as against the consensus alone (--no-repair-detrend, whose labels are those of a
    curation that detrends nothing)."""
    d = make_demos(n_demos=10, dim=3, seed=seed, segment_len=(30, 30), magnitude=0.5)
    kw = dict(frame_index=d.frame_index)

    def run(**options):
        return curate(d.state, d.action, d.episode_index, CurationConfig(phase=TIME, **options), **kw)

    new, wide, short = run(), run(detrend_window=121), run(repair_detrend_window=0)
    np.testing.assert_array_equal(new.target, wide.target)
    np.testing.assert_array_equal(new.repair_z, wide.z)
    np.testing.assert_array_equal(new.weight, short.weight)
    np.testing.assert_array_equal(new.z, short.z)
    consensus, flat = run(repair_detrend=False), run(repair_detrend=False, detrend_window=0)
    np.testing.assert_array_equal(consensus.target, flat.target)
    np.testing.assert_array_equal(consensus.repair_z, flat.z)
    np.testing.assert_array_equal(consensus.weight, short.weight)
    slip = d.corrupted
    err = lambda r: np.linalg.norm(r.target - d.clean_action, axis=1)[slip].mean()  # noqa: E731
    assert err(new) < 0.9 * err(short)  # seed 0: 0.085 against 0.137 m/s
    assert err(new) < 1.05 * err(consensus)  # 0.085 against 0.084


def test_a_smaller_repair_cutoff_repairs_further_and_leaves_the_trust_alone(seed: int) -> None:
    """--repair-tukey-c (not in the paper): with a smaller c_r a label with the same evidence z is pulled
    further toward the anchor (slip labels closer to the clean command), while the weights stay the
    trust's (c_r = --tukey-c = 4.685 was the repair's strength before 2026-12-17; the default is 3)."""
    d = make_demos(n_demos=10, dim=3, seed=seed, magnitude=0.2)
    kw = dict(frame_index=d.frame_index)
    base = curate(d.state, d.action, d.episode_index, CurationConfig(phase=TIME, repair_tukey_c=4.685), **kw)
    strong = curate(d.state, d.action, d.episode_index, CurationConfig(phase=TIME, repair_tukey_c=2.5), **kw)
    np.testing.assert_array_equal(strong.weight, base.weight)
    moved_base = np.linalg.norm(base.target - d.action, axis=1)
    moved_strong = np.linalg.norm(strong.target - d.action, axis=1)
    evidence = base.repair_z > 0
    assert np.all(moved_strong[evidence] >= moved_base[evidence] - 1e-12)
    assert moved_strong[evidence].mean() > 1.2 * moved_base[evidence].mean()
    np.testing.assert_allclose(strong.target[~evidence], d.action[~evidence], rtol=0, atol=1e-15)  # no repair
    slip = d.corrupted
    err = lambda r: np.linalg.norm(r.target - d.clean_action, axis=1)[slip].mean()  # noqa: E731
    assert err(strong) < err(base)
