"""The `pacer_hopper` env plugin and its slip-up perturbation model (lerobot_env_pacer_hopper)."""

from __future__ import annotations

import numpy as np
import pytest
from lerobot_env_pacer_hopper import ActionPerturber, PacerHopperEnv, PerturbationSpec

HIGH_RATE = PerturbationSpec(rate=200.0, min_len=3, max_len=6, magnitude=(0.4, 0.5), max_joints=2)


def bounded_actions(n: int, seed: int = 0) -> np.ndarray:
    """Actions in [-0.4, 0.4]: with offsets <= 0.5 a perturbed action can never clip back to the original."""
    return np.random.default_rng(seed).uniform(-0.4, 0.4, size=(n, 3))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the True runs of a boolean mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def test_perturbation_mask_marks_exactly_the_changed_actions():
    perturber = ActionPerturber(HIGH_RATE, -np.ones(3), np.ones(3))
    perturber.reset(np.random.default_rng(3))
    commanded = bounded_actions(2000)
    executed, mask = zip(*(perturber.apply(a) for a in commanded), strict=True)
    executed, mask = np.asarray(executed), np.asarray(mask)
    changed = np.any(np.abs(executed - commanded) > 1e-12, axis=1)
    assert mask.any() and not mask.all()
    np.testing.assert_array_equal(mask, changed)


def test_perturbation_segments_are_short_constant_offsets_on_at_most_two_joints():
    perturber = ActionPerturber(HIGH_RATE, -np.ones(3), np.ones(3))
    perturber.reset(np.random.default_rng(4))
    commanded = bounded_actions(3000, seed=1)
    executed, mask = zip(*(perturber.apply(a) for a in commanded), strict=True)
    offset = np.asarray(executed) - commanded
    mask = np.asarray(mask)
    for start, stop in runs(mask):
        seg = offset[start:stop]
        # adjacent segments can touch: split the run where the offset changes
        cuts = np.flatnonzero(np.any(np.abs(np.diff(seg, axis=0)) > 1e-9, axis=1)) + 1
        for piece in np.split(seg, cuts):
            assert HIGH_RATE.min_len <= len(piece) <= HIGH_RATE.max_len
            moved = np.abs(piece[0]) > 1e-12
            assert 1 <= moved.sum() <= HIGH_RATE.max_joints
            assert np.all((np.abs(piece[0][moved]) >= 0.4 - 1e-9) & (np.abs(piece[0][moved]) <= 0.5 + 1e-9))


def test_bad_perturbation_spec_names_the_field():
    with pytest.raises(ValueError, match="min_len"):
        PerturbationSpec(min_len=5, max_len=2)


def test_env_perturbation_schedule_is_a_function_of_the_reset_seed():
    def flags(seed: int) -> list[bool]:
        env = PacerHopperEnv(episode_length=200, perturbation=HIGH_RATE, render_mode=None)
        env.reset(seed=seed)
        out = []
        for a in bounded_actions(60, seed=2):
            *_, terminated, truncated, info = env.step(a)
            out.append(info["perturbed"])
            if terminated or truncated:
                break
        env.close()
        return out

    assert flags(5) == flags(5)
    assert any(flags(5))
    assert flags(5) != flags(6)


def test_clean_env_executes_the_policy_action():
    env = PacerHopperEnv(episode_length=50, perturbation=None, render_mode=None)
    obs, _ = env.reset(seed=0)
    assert obs["agent_pos"].shape == (11,) and obs["agent_pos"].dtype == np.float32
    a = np.array([0.3, -0.2, 0.1])
    *_, info = env.step(a)
    assert not info["perturbed"]
    np.testing.assert_allclose(info["executed_action"], a, atol=1e-6)


def test_lerobot_builds_the_env_from_its_type_name():
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env, make_env_config

    assert "pacer_hopper" in EnvConfig.get_known_choices()
    cfg = make_env_config("pacer_hopper", setting="perturbed", episode_length=30)
    vec = make_env(cfg, n_envs=2)["pacer_hopper"][0]
    try:
        obs, _ = vec.reset(seed=[0, 1])
        assert obs["agent_pos"].shape == (2, 11)
        assert vec.call("_max_episode_steps") == (30, 30)
        _, reward, *_ = vec.step(np.zeros((2, 3)))
        assert reward.shape == (2,)
    finally:
        vec.close()
    assert cfg.features_map["agent_pos"] == "observation.state"


def test_unknown_setting_is_a_clear_error():
    from lerobot_env_pacer_hopper import PacerHopperEnvConfig

    with pytest.raises(ValueError, match="--env.setting"):
        PacerHopperEnvConfig(setting="noisy")
