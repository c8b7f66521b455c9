"""In-process checks of the policy losses, built the way lerobot-train builds them (fast)."""

import json

import numpy as np
import pytest
import torch
from _policy_utils import build_in_process, fit, make_tiny_demos, write_dataset
from lerobot.utils.constants import ACTION, OBS_STATE

TYPES = ["pacer", "pacer_bc", "pacer_wbc", "pacer_bcrnn", "pacer_ileed"]


@pytest.fixture(scope="module")
def demos():
    return make_tiny_demos()


@pytest.fixture(scope="module")
def curated_root(tmp_path_factory, demos):
    """Weight 0.05 and the clean action as target on the corrupted frames."""
    return write_dataset(tmp_path_factory.mktemp("curated") / "ds", demos)


@pytest.fixture(scope="module")
def raw_root(tmp_path_factory, demos):
    return write_dataset(tmp_path_factory.mktemp("raw") / "ds", demos, curated=False)


def _grads(policy, batch) -> torch.Tensor:
    policy.zero_grad()
    loss, _ = policy.forward(batch)
    loss.backward()
    return torch.cat([p.grad.reshape(-1) for p in policy.parameters()])


def _subset(batch: dict, keep: torch.Tensor) -> dict:
    return {
        k: v[keep] if isinstance(v, torch.Tensor) and v.shape[:1] == keep.shape else v
        for k, v in batch.items()
    }


def test_zero_weight_frames_have_no_influence_on_the_gradient(tmp_path, demos):
    weight = np.where(demos.corrupted, 0.0, 1.0)
    garbage = demos.clean_action + 50.0 * demos.corrupted[:, None]  # huge targets, but weight 0
    root = write_dataset(tmp_path / "ds", demos, weight=weight, target=garbage)
    policy, batch, _ = build_in_process(root, "pacer")
    keep = torch.from_numpy(~demos.corrupted)
    full = _grads(policy, batch)
    kept = _grads(policy, _subset(batch, keep))
    # mean over B frames of w*huber == (B_kept / B) * mean over the kept frames
    torch.testing.assert_close(full, kept * keep.float().mean(), rtol=1e-5, atol=1e-7)


def test_low_weight_corrupted_segment_moves_the_policy_less_than_bc(curated_root, demos):
    torch.manual_seed(0)
    pacer_weights_only, batch, post = build_in_process(curated_root, "pacer", use_repaired_targets=False)
    bc, _, _ = build_in_process(curated_root, "pacer_bc")
    bc.load_state_dict(pacer_weights_only.state_dict())
    fit(pacer_weights_only, batch)
    fit(bc, batch)
    bad = torch.from_numpy(demos.corrupted)
    clean = torch.from_numpy(demos.clean_action[demos.corrupted]).float()

    def deviation(policy) -> float:
        action = post(policy.select_action({OBS_STATE: batch[OBS_STATE][bad]}))
        return float((action - clean).norm(dim=-1).mean())

    # the executed actions are offset by |(1.5, -1.5)| = 2.1 on the corrupted frames
    assert deviation(pacer_weights_only) < 0.5 * deviation(bc)


def test_repaired_targets_are_normalised_like_the_action(tmp_path, demos):
    root = write_dataset(tmp_path / "ds", demos, weight=np.ones(len(demos.state)), target=demos.action)
    policy, batch, _ = build_in_process(root, "pacer")
    weight, target = policy.labels.gather(batch)
    torch.testing.assert_close(target, batch[ACTION].float())
    torch.testing.assert_close(weight, torch.ones_like(weight))


def test_pacer_with_unit_weights_and_raw_targets_equals_bc(tmp_path, demos):
    root = write_dataset(tmp_path / "ds", demos, weight=np.ones(len(demos.state)), target=demos.action)
    pacer, batch, _ = build_in_process(root, "pacer")
    bc, _, _ = build_in_process(root, "pacer_bc")
    bc.load_state_dict(pacer.state_dict())
    loss_pacer, _ = pacer.forward(batch)
    loss_bc, _ = bc.forward(batch)
    torch.testing.assert_close(loss_pacer, loss_bc)
    torch.testing.assert_close(_grads(pacer, batch), _grads(bc, batch))


def _with_record(root, lambda_debias: float | None):
    """`root` with a meta/pacer/curation.json whose hyperparameters carry `lambda_debias`."""
    from pacer_curate.schema import CURATION_PATH

    hyperparameters = {} if lambda_debias is None else {"lambda_debias": lambda_debias}
    (root / CURATION_PATH).parent.mkdir(parents=True, exist_ok=True)
    (root / CURATION_PATH).write_text(json.dumps({"hyperparameters": hyperparameters}))
    return root


@pytest.mark.parametrize(
    ("lambda_debias", "overrides", "weighted"),
    [
        (1.0, {}, False),  # the default curation: its distrusted labels were replaced outright
        (0.5, {}, True),  # --preset paper: half-repaired labels keep the paper's weighted loss
        (None, {}, True),  # a record without the constant keeps the weights
        (1.0, {"use_weights": True}, True),  # an explicit choice wins
        (0.5, {"use_weights": False}, False),
        (1.0, {"use_repaired_targets": False}, True),  # raw targets are always weighted
    ],
)
def test_unset_use_weights_follows_the_curation_record(tmp_path, demos, lambda_debias, overrides, weighted):
    weight = np.where(demos.corrupted, 0.05, 1.0)
    root = _with_record(write_dataset(tmp_path / "ds", demos, weight=weight), lambda_debias)
    policy, batch, _ = build_in_process(root, "pacer", **overrides)
    assert policy.config.use_weights is weighted  # resolved, so the checkpoint's config says what ran
    got, _ = policy.labels.gather(batch)
    if weighted:
        torch.testing.assert_close(got.double(), torch.from_numpy(weight)[batch["index"].long()])
    else:
        assert got is None
    _, info = policy.forward(batch)
    assert ("mean_weight" in info) is weighted


def test_an_unreadable_curation_record_is_refused_naming_the_file_and_the_choice(tmp_path, demos):
    from pacer_curate.schema import CURATION_PATH

    root = _with_record(write_dataset(tmp_path / "ds", demos), 1.0)
    (root / CURATION_PATH).write_text("{not json")
    with pytest.raises(ValueError, match=r"curation\.json has no readable 'hyperparameters'.*use_weights"):
        build_in_process(root, "pacer")
    policy, _, _ = build_in_process(root, "pacer", use_weights=True)  # an explicit choice never reads it
    assert policy.config.use_weights is True


def test_unset_use_weights_without_a_curation_record_keeps_the_weights(curated_root):
    policy, batch, _ = build_in_process(curated_root, "pacer")
    assert policy.config.use_weights is True
    got, _ = policy.labels.gather(batch)
    assert float(got.min()) < 0.5


@pytest.mark.parametrize("policy_type", TYPES)
def test_forward_reduction_none_returns_per_sample_losses(curated_root, policy_type):
    extra = {"warmup_steps": 0} if policy_type == "pacer_ileed" else {}
    policy, batch, _ = build_in_process(curated_root, policy_type, **extra)
    per_sample, _ = policy.forward(batch, reduction="none")
    mean, _ = policy.forward(batch)
    assert per_sample.shape == (batch[ACTION].shape[0],)
    torch.testing.assert_close(per_sample.mean(), mean)
    with pytest.raises(ValueError, match="reduction"):
        policy.forward(batch, reduction="sum")


@pytest.mark.parametrize("policy_type", ["pacer", "pacer_wbc"])
def test_uncurated_dataset_is_rejected_with_a_pacer_curate_hint(raw_root, policy_type):
    with pytest.raises(ValueError, match="run `pacer-curate"):
        build_in_process(raw_root, policy_type)


def test_baselines_refuse_a_replace_action_curation_but_pacer_accepts_it(tmp_path, demos):
    root = write_dataset(tmp_path / "ds", demos, replace_action=True)
    for policy_type in ["pacer_bc", "pacer_wbc", "pacer_bcrnn", "pacer_ileed"]:
        with pytest.raises(ValueError, match="--replace-action"):
            build_in_process(root, policy_type)
    policy, batch, _ = build_in_process(root, "pacer")
    assert torch.isfinite(policy.forward(batch)[0])


def test_baselines_train_on_an_uncurated_dataset(raw_root):
    for policy_type in ["pacer_bc", "pacer_bcrnn", "pacer_ileed"]:
        policy, batch, _ = build_in_process(raw_root, policy_type)
        loss, _ = policy.forward(batch)
        assert torch.isfinite(loss)


def test_wbc_weights_each_demo_by_one_minus_its_ground_truth_corruption_mass(curated_root, demos):
    policy, batch, _ = build_in_process(curated_root, "pacer_wbc")
    weight, _ = policy.labels.gather(batch)
    episode = batch["episode_index"].numpy()
    for e in np.unique(demos.episode_index):
        mass = demos.corrupted[demos.episode_index == e].mean()
        np.testing.assert_allclose(weight.numpy()[episode == e], max(1.0 - mass, 0.02), rtol=1e-6)
    assert policy.demo_mass[0] == pytest.approx(6 / 24)


def test_wbc_estimates_the_mass_from_pacer_weight_without_ground_truth(curated_root, demos):
    policy, batch, _ = build_in_process(curated_root, "pacer_wbc", corruption_source="pacer")
    trust = np.where(demos.corrupted, 0.05, 1.0)  # what write_dataset stored as pacer.weight
    for e in np.unique(demos.episode_index):
        expected = np.mean(1.0 - trust[demos.episode_index == e])
        assert policy.demo_mass[int(e)] == pytest.approx(expected, rel=1e-6)


def test_bcrnn_keeps_its_hidden_state_across_calls_until_reset(curated_root):
    policy, batch, _ = build_in_process(curated_root, "pacer_bcrnn")
    obs = {OBS_STATE: batch[OBS_STATE][:2, 0]}
    first = policy.select_action(obs)
    second = policy.select_action(obs)
    assert not torch.allclose(first, second)
    policy.reset()
    torch.testing.assert_close(policy.select_action(obs), first)


def test_bcrnn_masks_padded_frames_of_a_window(curated_root):
    policy, batch, _ = build_in_process(curated_root, "pacer_bcrnn")
    assert batch["action_is_pad"].any()
    moved = dict(batch)
    pad = batch["action_is_pad"]
    moved[ACTION] = torch.where(pad[..., None], batch[ACTION] + 100.0, batch[ACTION])
    torch.testing.assert_close(policy.forward(moved)[0], policy.forward(batch)[0])


def test_ileed_expertise_is_one_in_warmup_then_clamped_to_rho_min_and_one(curated_root):
    policy, batch, _ = build_in_process(curated_root, "pacer_ileed", warmup_steps=2)
    assert policy.forward(batch)[1]["rho"] == 1.0
    policy.update()
    policy.update()
    _, info = policy.forward(batch)
    assert info["warmup"] == 0.0 and "aux" in info
    with torch.no_grad():
        policy.omega.weight.mul_(1e3)
        rho = policy.expertise(batch[OBS_STATE][:, 0], batch["episode_index"])
    assert float(rho.min()) >= 0.05 and float(rho.max()) <= 1.0
    assert float(rho.min()) == pytest.approx(0.05)


def test_ileed_action_is_the_mixture_mean(curated_root):
    policy, batch, _ = build_in_process(curated_root, "pacer_ileed")
    state = batch[OBS_STATE][:5, 0]
    logits, mu, _ = policy.mixture(state)
    expected = (torch.softmax(logits, -1)[..., None] * mu).sum(1)
    torch.testing.assert_close(policy.select_action({OBS_STATE: state}), expected)
