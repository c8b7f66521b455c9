"""--action-frame (pacer_curate/frame.py; not in the paper): position targets are curated as a - x."""

from __future__ import annotations

import numpy as np
import pytest

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.frame import choose_action_frame, position_target_ratio
from pacer_curate.pipeline import curate
from pacer_curate.schema import POSITION_TARGET_RATIO
from pacer_curate.synthetic import make_demos

TIME = PhaseConfig(method="time")


def _label_error(res, action: np.ndarray, command: np.ndarray) -> float:
    """mean ||y* - c|| over mean ||a - c||: 1 = as far from the operator's command as the recorded labels."""
    return float(
        np.linalg.norm(res.target - command, axis=1).mean() / np.linalg.norm(action - command, axis=1).mean()
    )


def test_auto_takes_position_targets_for_delta_and_velocities_for_absolute(seed: int) -> None:
    from recipes.regimes.simulator import Regime, return_home_demos, teleop_demos
    from recipes.regimes.simulator import make_demos as regime_demos

    state, action, _ = teleop_demos(10, 26, seed)  # action = the next joint target
    assert position_target_ratio(state, action) < POSITION_TARGET_RATIO / 2
    assert choose_action_frame(state, action, "auto") == "delta"
    project, regime = make_demos(n_demos=4, dim=3, seed=seed), regime_demos(Regime(dim=7), seed)
    velocities = [return_home_demos(4, 6, seed)[:2], (project.state, project.action)]
    velocities.append((regime.state, regime.action))
    for state, action in velocities:  # commanded velocities of the state's own dimension
        assert position_target_ratio(state, action) > 2 * POSITION_TARGET_RATIO
        assert choose_action_frame(state, action, "auto") == "absolute"
    assert choose_action_frame(state, action, "delta") == "delta"  # an explicit choice is kept
    assert choose_action_frame(state, action[:, :2], "auto") == "absolute"  # other dimensions


def test_delta_frame_refuses_actions_of_another_dimension_with_the_fix() -> None:
    d = make_demos(n_demos=3, dim=3, seed=0)
    with pytest.raises(ValueError, match=r"3 dimensions and the states 2; use --action-frame absolute"):
        curate(d.state[:, :2], d.action, d.episode_index, CurationConfig(action_frame="delta", phase=TIME))


def test_delta_frame_keeps_posture_out_of_the_repair_of_position_targets(seed: int) -> None:
    """Teleop demos whose postures differ: compared as recorded, the repair pulls clean targets toward the
    other demos' postures (2.4-4.2x the recorded labels' error on seeds 0-5); as a - x, 0.44-0.78 of that
    (the demos' amplitudes still differ on purpose), and the trust stays calibrated."""
    from recipes.regimes.simulator import teleop_demos

    state, action, episode, command = teleop_demos(30, 26, seed, with_command=True)
    auto = curate(state, action, episode, CurationConfig(phase=TIME))
    absolute = curate(state, action, episode, CurationConfig(phase=TIME, action_frame="absolute"))
    assert auto.action_frame == {-1: "delta"} and absolute.action_frame == {-1: "absolute"}
    assert _label_error(auto, action, command) < 0.85 * _label_error(absolute, action, command)
    assert np.mean(auto.weight < 0.5) <= 0.02


def test_delta_frame_detects_slips_of_position_targets_that_postures_hide(seed: int) -> None:
    """The regime simulator's slips, recorded as next targets of a state with a per-demo offset (posture):
    in the recorded frame the offsets drown the slips (AUROC 0.65-0.77 on seeds 0-5); in the delta frame
    they cancel (0.82-0.96)."""
    from pacer_curate.metrics import detection_metrics
    from recipes.regimes.simulator import FPS, Regime
    from recipes.regimes.simulator import make_demos as regime_demos

    d = regime_demos(Regime(dim=2), seed)
    rng = np.random.default_rng(seed)
    offset = 0.03 * rng.normal(size=(d.episode_index.max() + 1, 2))[d.episode_index]
    state, target = d.state + offset, d.state + offset + d.action / FPS
    auroc = {
        frame: detection_metrics(
            curate(state, target, d.episode_index, CurationConfig(phase=TIME, action_frame=frame)).weight,
            d.corrupted,
        )["auroc"]
        for frame in ("absolute", "auto")
    }
    assert auroc["auto"] >= 0.8 and auroc["auto"] > auroc["absolute"] + 0.1


def test_delta_frame_returns_labels_in_the_recorded_frame(seed: int) -> None:
    """y* = u* + x: with no pull toward the consensus the labels are the recorded targets (to rounding),
    and with the default pull they stay next to them, not next to a - x."""
    from recipes.regimes.simulator import teleop_demos

    state, action, episode = teleop_demos(6, 7, seed)
    unpulled = curate(state, action, episode, CurationConfig(phase=TIME, lambda_debias=0.0))
    assert unpulled.action_frame[-1] == "delta"
    np.testing.assert_allclose(unpulled.target, action, rtol=0, atol=1e-12)
    pulled = curate(state, action, episode, CurationConfig(phase=TIME))
    step = np.linalg.norm(action - state, axis=1).mean()
    assert np.linalg.norm(pulled.target - action, axis=1).mean() < 0.5 * step


def test_the_action_frame_benchmark_writes_both_tables_with_its_command(tmp_path) -> None:
    from benchmarks import action_frame

    out = tmp_path / "page.md"
    assert action_frame.main(["--seeds", "0", "--out", str(out)]) == 0
    page = out.read_text()
    assert "Command: `python -m benchmarks.action_frame --seeds 0 --out " in page and "Machine: " in page
    rows = [line for line in page.splitlines() if line.startswith("| 0 |")]
    assert len(rows) == 2  # one row of each table for seed 0
    default, absolute = (float(v) for v in rows[0].split("|")[3:5])
    assert default < absolute  # the label table: the delta frame moves clean targets less
