"""`lerobot-train --sample_weighting.type=pacer`: PACER's per-frame weights for any LeRobot policy.

In-process checks of the weighter, of the per-sample losses the plugin gives ACT and diffusion, and of
LeRobot's own weighted training step (`lerobot_train.update_policy`) with them; one slow end-to-end run of
the real `lerobot-train` with `--policy.type=act` on a `pacer-curate` output with a camera.
"""

import copy
import re

import lerobot_policy_pacer
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from _cli_utils import FAST, make_dataset, run_cli
from _policy_utils import (
    build_in_process,
    lerobot_train,
    make_tiny_demos,
    pretrained_dir,
    train_args,
    write_dataset,
)
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils import sample_weighting as lerobot_sample_weighting
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from lerobot.utils.sample_weighting import SampleWeightingConfig, UniformWeighter
from lerobot_policy_pacer.sample_weighting import PacerWeighter, add_per_sample_loss

from pacer_curate.schema import LOW_TRUST, WEIGHT, column_to_numpy

PACER = SampleWeightingConfig(type="pacer")
CHUNK = 4
TINY_ACT = {
    "chunk_size": CHUNK,
    "n_action_steps": CHUNK,
    "dim_model": 16,
    "n_heads": 2,
    "dim_feedforward": 32,
    "n_encoder_layers": 1,
    "n_decoder_layers": 1,
    "n_vae_encoder_layers": 1,
    "latent_dim": 4,
}
"""The sizes of the tiny ACT of these tests, in process and as `lerobot-train --policy.*` arguments."""


@pytest.fixture(scope="module")
def demos():
    return make_tiny_demos()


@pytest.fixture(scope="module")
def trust(demos) -> np.ndarray:
    """Per-frame weights: 0 on the corrupted frames, spread values in [0.2, 1] elsewhere."""
    spread = np.linspace(0.2, 1.0, len(demos.state))
    return np.where(demos.corrupted, 0.0, spread).astype(np.float32)


@pytest.fixture(scope="module")
def curated_root(tmp_path_factory, demos, trust):
    return write_dataset(tmp_path_factory.mktemp("weighted") / "ds", demos, weight=trust)


def make_weighter(root, policy=None, config: SampleWeightingConfig = PACER):
    """What lerobot-train does: LeRobot's `make_sample_weighter`, looked up in its module at call time."""
    policy = tiny_act() if policy is None else policy
    return lerobot_sample_weighting.make_sample_weighter(
        config, policy, torch.device("cpu"), dataset_root=str(root), dataset_repo_id="local/tiny"
    )


def tiny_config(config_class, input_features: dict[str, PolicyFeature], **options):
    """A CPU config of `config_class` for `input_features` and a 2-D action, without a pretrained backbone."""
    return config_class(
        input_features=input_features,
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,))},
        device="cpu",
        push_to_hub=False,
        pretrained_backbone_weights=None,
        **options,
    )


def tiny_act(**overrides):
    from lerobot.policies.act import ACTConfig, ACTPolicy

    vec = PolicyFeature(type=FeatureType.STATE, shape=(2,))
    env = PolicyFeature(type=FeatureType.ENV, shape=(2,))
    config = tiny_config(ACTConfig, {OBS_STATE: vec, OBS_ENV_STATE: env}, **(TINY_ACT | overrides))
    torch.manual_seed(0)
    return ACTPolicy(config)


def act_batch(demos, index: np.ndarray) -> dict[str, torch.Tensor]:
    """An ACT training batch of the dataset frames `index`: chunks of the next CHUNK actions, padded."""
    n = len(demos.state)
    steps = index[:, None] + np.arange(CHUNK)[None, :]
    episode = demos.episode_index
    same_episode = (steps < n) & (episode[np.minimum(steps, n - 1)] == episode[index, None])
    steps = np.where(same_episode, steps, index[:, None])
    state = torch.from_numpy(demos.state[index]).float()
    return {
        OBS_STATE: state,
        OBS_ENV_STATE: state.flip(-1),
        ACTION: torch.from_numpy(demos.action[steps]).float(),
        "action_is_pad": torch.from_numpy(~same_episode),
        "index": torch.from_numpy(index),
    }


# --- the weighter --------------------------------------------------------------------------------------
def test_make_sample_weighter_builds_the_pacer_weighter_and_keeps_lerobots_own_types(curated_root):
    assert isinstance(make_weighter(curated_root), PacerWeighter)
    uniform = make_weighter(curated_root, config=SampleWeightingConfig(type="uniform"))
    assert isinstance(uniform, UniformWeighter)
    with pytest.raises(ValueError, match="Unknown sample weighting type"):
        make_weighter(curated_root, config=SampleWeightingConfig(type="nope"))
    assert lerobot_sample_weighting.make_sample_weighter(None, None, "cpu") is None


def test_install_is_idempotent():
    installed = lerobot_sample_weighting.make_sample_weighter
    lerobot_policy_pacer.sample_weighting.install()
    lerobot_policy_pacer.sample_weighting.install()
    assert lerobot_sample_weighting.make_sample_weighter is installed
    assert not getattr(installed.__wrapped__, "serves_pacer", False)  # wraps LeRobot's own function once


def test_batch_weights_are_the_frames_pacer_weight_with_their_statistics(curated_root, trust):
    weighter = make_weighter(curated_root)
    index = np.random.default_rng(0).permutation(len(trust))[:20]
    weights, stats = weighter.compute_batch_weights({"index": torch.from_numpy(index)})
    np.testing.assert_allclose(weights.numpy(), trust[index], rtol=0, atol=0)
    assert stats == pytest.approx(
        {
            "mean_weight": trust[index].mean(),
            "min_weight": trust[index].min(),
            "low_trust_frac": (trust[index] < LOW_TRUST).mean(),
        },
        rel=1e-6,
    )
    assert weighter.get_stats()["num_frames"] == len(trust)
    assert weighter.get_stats()["mean_weight"] == pytest.approx(trust.mean(), rel=1e-6)


def test_uncurated_dataset_is_rejected_with_a_pacer_curate_hint(tmp_path, demos):
    raw = write_dataset(tmp_path / "raw", demos, curated=False)
    with pytest.raises(
        ValueError, match=r"--sample_weighting.type=pacer needs .*pacer.weight.*run `pacer-curate"
    ):
        make_weighter(raw)


def test_pacer_policy_refuses_to_count_the_weights_twice(curated_root):
    policy, _, _ = build_in_process(curated_root, "pacer")
    with pytest.raises(ValueError, match="count twice"):
        make_weighter(curated_root, policy)
    unweighted, _, _ = build_in_process(curated_root, "pacer", use_weights=False)
    assert isinstance(make_weighter(curated_root, unweighted), PacerWeighter)


def test_policy_without_per_sample_loss_is_refused_clearly():
    class NoReduction:
        name = "vqbet"
        config = type("Config", (), {"type": "vqbet"})()

        def forward(self, batch):
            raise AssertionError("not called")

    with pytest.raises(ValueError, match=r"reduction='none'.*--policy.type=vqbet"):
        add_per_sample_loss(NoReduction())


# --- per-sample losses of ACT and diffusion ------------------------------------------------------------
def test_act_per_sample_losses_average_exactly_to_acts_own_loss(demos):
    policy = tiny_act()
    policy.train()
    batch = act_batch(demos, np.arange(len(demos.state))[::3])
    assert batch["action_is_pad"].any()  # frames at episode ends: ACT's global masked mean is exercised
    torch.manual_seed(1)
    own, own_info = policy.forward(batch)
    add_per_sample_loss(policy)
    torch.manual_seed(1)
    per_sample, info = policy.forward(batch, reduction="none")
    assert per_sample.shape == (len(batch["index"]),)
    torch.testing.assert_close(per_sample.mean(), own)
    assert info["kld_loss"] == pytest.approx(own_info["kld_loss"], rel=1e-5)
    torch.manual_seed(1)
    torch.testing.assert_close(policy.forward(batch)[0], own)  # reduction="mean": ACT's own forward
    add_per_sample_loss(policy)  # a second call leaves the adapted forward alone
    with pytest.raises(ValueError, match="reduction"):
        policy.forward(batch, reduction="sum")


def _update_once(policy, batch: dict, weighter) -> tuple[dict[str, torch.Tensor], dict]:
    """One step of LeRobot's own training update (`lerobot_train.update_policy`) with `weighter`."""
    from accelerate import Accelerator
    from lerobot.scripts.lerobot_train import update_policy
    from lerobot.utils.logging_utils import AverageMeter, MetricsTracker

    policy = copy.deepcopy(policy)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    tracker = MetricsTracker(
        batch_size=len(batch["index"]),
        num_frames=100,
        num_episodes=4,
        metrics={name: AverageMeter(name) for name in ("loss", "grad_norm", "lr", "update_s")},
    )
    torch.manual_seed(2)
    _, output = update_policy(
        tracker, policy, batch, optimizer, 1.0, accelerator=Accelerator(cpu=True), sample_weighter=weighter
    )
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}, output


def test_zero_weight_frames_do_not_move_act_in_lerobots_weighted_update(tmp_path, curated_root, demos, trust):
    policy = tiny_act()
    add_per_sample_loss(policy)
    index = np.flatnonzero(demos.episode_index == 0)  # episode 0 has corrupted frames (weight 0)
    batch = act_batch(demos, index)
    garbage = dict(batch)
    zero = torch.from_numpy(trust[index] == 0)
    assert zero.any() and not zero.all()
    garbage[ACTION] = torch.where(zero[:, None, None], batch[ACTION] + 100.0, batch[ACTION])

    weighter = make_weighter(curated_root, policy)
    clean_params, output = _update_once(policy, batch, weighter)
    garbage_params, _ = _update_once(policy, garbage, weighter)
    for key, value in clean_params.items():
        torch.testing.assert_close(garbage_params[key], value, rtol=0, atol=1e-7)
    assert output["sample_weight_mean_weight"] == pytest.approx(trust[index].mean(), rel=1e-6)
    assert output["sample_weight_low_trust_frac"] == pytest.approx((trust[index] < LOW_TRUST).mean())

    # the same garbage with weight 1 must move the policy: the check above can fail
    ones = write_dataset(tmp_path / "ones", demos, weight=np.ones(len(trust)))
    unit = make_weighter(ones, policy)
    unit_clean, _ = _update_once(policy, batch, unit)
    unit_garbage, _ = _update_once(policy, garbage, unit)
    assert any(not torch.allclose(unit_clean[k], unit_garbage[k]) for k in unit_clean)


@pytest.mark.parametrize(("separate_encoders", "mask_padding"), [(True, False), (False, True)])
def test_diffusion_per_sample_losses_average_exactly_to_diffusions_own_loss(separate_encoders, mask_padding):
    pytest.importorskip("diffusers")  # LeRobot's `diffusion` extra
    from lerobot.policies.diffusion import DiffusionConfig, DiffusionPolicy

    n_obs, horizon, batch_size = 2, 8, 5
    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 32, 32))
    config = tiny_config(
        DiffusionConfig,
        {
            OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(2,)),
            "observation.images.a": image,
            "observation.images.b": image,
        },
        n_obs_steps=n_obs,
        horizon=horizon,
        n_action_steps=4,
        use_group_norm=True,
        spatial_softmax_num_keypoints=4,
        use_separate_rgb_encoder_per_camera=separate_encoders,
        down_dims=(8, 16),
        kernel_size=3,
        n_groups=4,
        diffusion_step_embed_dim=8,
        do_mask_loss_for_padding=mask_padding,
    )
    torch.manual_seed(0)
    policy = DiffusionPolicy(config)
    policy.train()
    pad = torch.zeros(batch_size, horizon, dtype=torch.bool)
    pad[0, 5:] = pad[3, 2:] = True
    batch = {
        OBS_STATE: torch.randn(batch_size, n_obs, 2),
        "observation.images.a": torch.rand(batch_size, n_obs, 3, 32, 32),
        "observation.images.b": torch.rand(batch_size, n_obs, 3, 32, 32),
        ACTION: torch.randn(batch_size, horizon, 2),
        "action_is_pad": pad,
        "index": torch.arange(batch_size),
    }
    torch.manual_seed(1)
    own, _ = policy.forward(batch)
    add_per_sample_loss(policy)
    torch.manual_seed(1)
    per_sample, _ = policy.forward(batch, reduction="none")
    assert per_sample.shape == (batch_size,)
    torch.testing.assert_close(per_sample.mean(), own)
    assert not torch.allclose(per_sample, per_sample.mean().expand(batch_size))  # really per sample


# --- the real lerobot-train ----------------------------------------------------------------------------
_STAT = re.compile(r"sample_weight_(mean_weight|min_weight|low_trust_frac):([0-9.]+)")


@pytest.mark.slow
def test_lerobot_train_act_with_pacer_sample_weighting_logs_the_weight_statistics(tmp_path):
    raw = make_dataset(tmp_path / "raw", n_episodes=3, video=True, corrupted=True)
    assert run_cli([raw, tmp_path / "curated", *FAST]) == 0  # pacer-curate IN OUT
    curated = tmp_path / "curated"
    weights = np.concatenate(
        [column_to_numpy(pq.read_table(f, columns=[WEIGHT])[WEIGHT])[:, 0] for f in curated.glob("data/*/*")]
    )
    assert (curated / "videos").is_dir() and weights.min() < 1.0

    argv = train_args(
        curated, tmp_path / "out", "--policy.type=act", "--sample_weighting.type=pacer", steps=3
    )
    argv = [a for a in argv if not a.startswith("--batch_size")] + [
        "--batch_size=4",
        *(f"--policy.{name}={value}" for name, value in TINY_ACT.items()),
        "--policy.pretrained_backbone_weights=null",
    ]
    result = lerobot_train(*argv)
    log = result.stdout + result.stderr
    assert result.returncode == 0, log[-4000:]
    assert (pretrained_dir(tmp_path / "out") / "model.safetensors").is_file()
    assert f"PACER sample weights from {curated}: {len(weights)} frames" in log
    assert f"mean {weights.mean():.3f}" in log  # the weighter read OUT's pacer.weight column
    stats = _STAT.findall(log)
    logged = {name: [float(v) for n, v in stats if n == name] for name in dict(stats)}
    assert sorted(logged) == ["low_trust_frac", "mean_weight", "min_weight"]
    assert all(len(values) == 3 for values in logged.values())  # one log line per step (--log_freq=1)
    # per-batch statistics of 4 frames: fractions are multiples of 1/4, weights within OUT's range
    assert all(abs(4 * v - round(4 * v)) < 1e-2 for v in logged["low_trust_frac"])
    assert all(weights.min() - 1e-3 <= v <= 1.0 for v in logged["mean_weight"] + logged["min_weight"])
