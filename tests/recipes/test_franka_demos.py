"""The scripted wiping operator: perturbation mask, pace variability, dataset, and a learnable phase."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("lerobot_env_pacer_wipe")

from recipes.franka_wipe.demos import DemoConfig, generate_demos, write_dataset  # noqa: E402


@pytest.fixture(scope="module")
def demos():
    return generate_demos(DemoConfig(n_demos=4, perturb_rate=2.0, perturb_length=10, seed=1))


def _runs(mask: np.ndarray) -> list[int]:
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    return list(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1))


def test_mask_marks_exactly_the_frames_whose_command_was_perturbed(demos) -> None:
    perturbed = np.linalg.norm(demos.action - demos.clean_action, axis=1) > 1e-6
    np.testing.assert_array_equal(perturbed, demos.corrupted)
    for rows in demos.episodes():
        assert _runs(demos.corrupted[rows]) == [10, 10]  # perturb_rate segments of perturb_length frames


def test_perturbation_bias_has_the_configured_speed(demos) -> None:
    bias = np.linalg.norm(demos.action - demos.clean_action, axis=1)[demos.corrupted]
    np.testing.assert_allclose(bias, demos.config.perturb_magnitude, rtol=1e-4)


def test_no_perturbation_rate_gives_clean_demos() -> None:
    clean = generate_demos(DemoConfig(n_demos=2, perturb_rate=0.0, seed=2))
    assert not clean.corrupted.any()
    np.testing.assert_array_equal(clean.action, clean.clean_action)


def test_demos_differ_in_pace(demos) -> None:
    lengths = [len(r) for r in demos.episodes()]
    assert len(set(lengths)) > 1
    lo, hi = demos.config.duration_range
    assert all(lo * demos.fps - 1 <= n <= hi * demos.fps + 1 for n in lengths)


def test_bad_options_are_rejected_with_the_option_named() -> None:
    with pytest.raises(ValueError, match="warp"):
        DemoConfig(warp=1.0)
    with pytest.raises(ValueError, match="n_demos"):
        DemoConfig(n_demos=1)


def test_dataset_holds_state_action_and_ground_truth_columns(demos, tmp_path) -> None:
    from recipes.franka_wipe.experiment import read_columns

    root = tmp_path / "wipe"
    write_dataset(demos, root)
    cols = read_columns(root, ["observation.state", "action", "ground_truth.corrupted", "episode_index"])
    np.testing.assert_allclose(cols["observation.state"], demos.state, atol=1e-6)
    np.testing.assert_allclose(cols["action"], demos.action, atol=1e-6)
    np.testing.assert_array_equal(cols["ground_truth.corrupted"] > 0.5, demos.corrupted)
    with pytest.raises(FileExistsError, match="already exists"):
        write_dataset(demos, root)


@pytest.mark.slow
def test_learned_state_only_phase_orders_every_demo_in_time(demos) -> None:
    """The open arc (0.9 of a loop) keeps start and end states apart, so g(x) can rank them (Sec. 3.2)."""
    from scipy.stats import kendalltau

    from pacer_curate.config import CurationConfig
    from pacer_curate.pipeline import curate

    res = curate(
        demos.state.astype(np.float64),
        demos.action.astype(np.float64),
        demos.episode_index,
        config=CurationConfig.from_preset("paper"),
    )
    for rows in demos.episodes():
        tau = kendalltau(demos.frame_index[rows], res.phase[rows])[0]
        assert tau > 0.9


@pytest.mark.slow
def test_full_circle_defeats_the_learned_phase_and_auto_uses_the_frame_order() -> None:
    """Start = end (the paper's Fig. 1): g(x) cannot rank the seam; ``--phase-method auto`` sees it."""
    from pacer_curate.config import PhaseConfig
    from pacer_curate.phase import estimate_phase_report

    cfg = DemoConfig(n_demos=4, perturb_rate=2.0, perturb_length=10, seed=1, arc_fraction=1.0)
    full = generate_demos(cfg)
    for rows in full.episodes():
        assert np.linalg.norm(full.state[rows[0]] - full.state[rows[-1]]) < 0.03  # back at the start
    state, episode = full.state.astype(np.float64), full.episode_index
    _, learned = estimate_phase_report(state, episode, PhaseConfig(method="learned"), seed=0)
    _, auto = estimate_phase_report(state, episode, PhaseConfig(method="auto"), seed=0)
    assert learned["verdict"] != "ok" and learned["seam"]["detected"]
    assert auto["method"] in ("aligned", "cyclic") and auto["verdict"] == "ok"
    assert min(auto["kendall_tau"].values()) > 0.9


def test_full_circle_demos_share_the_open_arcs_random_stream() -> None:
    cfg = DemoConfig(n_demos=2, seed=3)
    open_arc, full = generate_demos(cfg), generate_demos(DemoConfig(n_demos=2, seed=3, arc_fraction=1.0))
    np.testing.assert_array_equal(open_arc.corrupted[:40], full.corrupted[:40])  # same segments, same start
    np.testing.assert_allclose(open_arc.state[0], full.state[0])
    with pytest.raises(ValueError, match="arc_fraction"):
        DemoConfig(arc_fraction=1.2)


def test_outward_perturbations_push_away_from_the_circle_centre() -> None:
    d = generate_demos(DemoConfig(n_demos=2, perturb_direction="outward", seed=4))
    bias = (d.action - d.clean_action)[d.corrupted].astype(np.float64)
    radial = d.state[d.corrupted] - np.array([0.5, 0.0])
    cos = np.sum(bias * radial, axis=1) / (np.linalg.norm(bias, axis=1) * np.linalg.norm(radial, axis=1))
    assert np.median(cos) > 0.8  # along the outward normal of the reference point (the state drifts a little)
