"""The LeRobot env plugin `pacer_wipe`: discovered by distribution name, registered, builds a vector env."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

pytest.importorskip("lerobot_env_pacer_wipe")


def test_distribution_name_is_one_lerobot_imports() -> None:
    names = {d.metadata.get("Name") for d in importlib.metadata.distributions()}
    assert "lerobot_env_pacer_wipe" in {n.replace("-", "_") for n in names if n}


def test_env_type_pacer_wipe_is_registered_and_builds_a_vector_env(tmp_path) -> None:
    import lerobot_env_pacer_wipe  # noqa: F401
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    cfg = make_env_config("pacer_wipe", episode_length=3, metrics_path=str(tmp_path / "m.jsonl"))
    features = env_to_policy_features(cfg)
    assert features["observation.state"].shape == (2,) and features["action"].shape == (2,)
    envs = make_env(cfg, n_envs=1)
    vec = envs["pacer_wipe"][0]
    obs, _ = vec.reset(seed=[0])
    assert preprocess_observation(obs)["observation.state"].shape == (1, 2)
    assert vec.call("_max_episode_steps")[0] == 3
    for _ in range(3):
        obs, reward, terminated, truncated, info = vec.step(np.zeros((1, 2), dtype=np.float32))
    assert truncated[0]
    vec.close()
    lines = (tmp_path / "m.jsonl").read_text().splitlines()
    assert len(lines) == 1 and '"rmse"' in lines[0]


def test_env_arc_fraction_reaches_the_env() -> None:
    """`lerobot-eval --env.type=pacer_wipe --env.arc_fraction=1.0` rolls out the full circle."""
    import lerobot_env_pacer_wipe  # noqa: F401
    from lerobot.envs.factory import make_env, make_env_config

    for arc in (None, 1.0):
        kwargs = {"episode_length": 2} if arc is None else {"episode_length": 2, "arc_fraction": arc}
        vec = make_env(make_env_config("pacer_wipe", **kwargs), n_envs=1)["pacer_wipe"][0]
        assert vec.envs[0].unwrapped.circle.arc_fraction == (0.9 if arc is None else arc)
        vec.close()
