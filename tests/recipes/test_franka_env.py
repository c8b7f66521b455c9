"""The MuJoCo Franka wiping env: differential IK, height hold, episode end and metrics, rendering."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("lerobot_env_pacer_wipe")

from lerobot_env_pacer_wipe.env import WipeEnv  # noqa: E402
from lerobot_env_pacer_wipe.task import WipeCircle, path_metrics  # noqa: E402


@pytest.fixture(scope="module")
def env() -> WipeEnv:
    return WipeEnv(episode_length=400)


def _follow_circle(env: WipeEnv, n_steps: int = 160) -> tuple[list[float], dict, bool]:
    obs, _ = env.reset(seed=3)
    heights, info, terminated = [], {}, False
    c = env.circle
    for k in range(n_steps + 20):
        target = c.point(c.start_angle + c.arc * min(k + 1, n_steps) / n_steps)
        obs, _, terminated, truncated, info = env.step((target - obs["agent_pos"]) * env.fps * 0.5)
        heights.append(env.ee_height())
        if terminated or truncated:
            break
    return heights, info, terminated


def test_ik_tracks_a_commanded_planar_velocity(env: WipeEnv) -> None:
    obs, _ = env.reset(seed=0)
    command = np.array([0.08, -0.05])
    xy = [obs["agent_pos"]]
    for _ in range(30):
        obs, *_ = env.step(command)
        xy.append(obs["agent_pos"])
    velocity = np.diff(np.asarray(xy, dtype=np.float64), axis=0) * env.fps
    steady = velocity[10:].mean(axis=0)
    assert np.linalg.norm(steady - command) < 0.1 * np.linalg.norm(command)


def test_ee_height_and_orientation_are_held_while_wiping(env: WipeEnv) -> None:
    heights, _, _ = _follow_circle(env)
    assert np.max(np.abs(np.asarray(heights) - env.wipe_height)) < 0.005
    rot = env.data.site_xmat[env.ik.site_id].reshape(3, 3)
    assert rot[2, 2] < -0.99  # tool axis still points down


def test_episode_terminates_after_the_arc_with_the_path_metrics(env: WipeEnv) -> None:
    _, info, terminated = _follow_circle(env)
    assert terminated and info["is_success"]
    assert info["progress"] >= 1.0
    assert 0 < info["rmse"] <= info["max_dev"] < 0.03


def test_truncation_reports_partial_progress() -> None:
    env = WipeEnv(episode_length=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and not terminated
    assert info["progress"] < 0.05 and not info["is_success"]


def test_render_gives_an_rgb_frame_with_or_without_gl(env: WipeEnv) -> None:
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (env.height, env.width, 3) and frame.dtype == np.uint8
    drawing = env._draw_top_view()  # the no-GL fallback
    assert drawing.shape == frame.shape and drawing.std() > 0


def test_path_metrics_measure_radial_distance_from_the_circle() -> None:
    circle = WipeCircle()
    angles = np.linspace(circle.start_angle, circle.start_angle + circle.arc, 50)
    on = circle.point(angles)
    assert path_metrics(circle, on)["rmse"] < 1e-12
    centre = np.asarray(circle.center)
    out = centre + (on - centre) * (circle.radius + 0.02) / circle.radius
    m = path_metrics(circle, out)
    assert m["rmse"] == pytest.approx(0.02) and m["max_dev"] == pytest.approx(0.02)
    assert m["progress"] == pytest.approx(1.0, abs=1e-6)


def test_more_than_one_loop_is_rejected_because_every_state_is_revisited() -> None:
    with pytest.raises(ValueError, match="arc_fraction"):
        WipeCircle(arc_fraction=1.5)
    assert WipeCircle(arc_fraction=1.0).arc == pytest.approx(2 * np.pi)


def test_full_circle_episode_ends_after_the_whole_loop() -> None:
    full = WipeEnv(episode_length=400, arc_fraction=1.0)
    _, info, terminated = _follow_circle(full)
    assert terminated and info["is_success"] and info["progress"] >= 1.0
    assert full.circle.radial_deviation(full.path()).max() < 0.03
    swept = full.circle.swept_angle(full.path())
    assert swept[-1] >= 2 * np.pi and swept[: len(swept) // 2].max() < 1.2 * np.pi  # not done half-way
    m = path_metrics(WipeCircle(arc_fraction=0.9), full.path())  # the same path is 1/0.9 of the open arc
    assert m["progress"] == pytest.approx(info["progress"] / 0.9, rel=1e-6)


def test_env_config_passes_the_arc_to_the_env() -> None:
    from lerobot_env_pacer_wipe.config import PacerWipeEnvConfig

    assert PacerWipeEnvConfig().gym_kwargs["arc_fraction"] == 0.9
    assert PacerWipeEnvConfig(arc_fraction=1.0).gym_kwargs["arc_fraction"] == 1.0
