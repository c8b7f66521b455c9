"""`lerobot-train --sample_weighting.type=pacer`: PACER's trust weights w (Sec. 3.4) for any LeRobot policy.

LeRobot 0.6.1's training step (`lerobot.scripts.lerobot_train.update_policy`) already has a weighted-loss
path: with a `SampleWeighter` it calls `policy.forward(batch, reduction="none")` for the (B,) per-sample
losses l_i and minimises

    L = sum_i w_i l_i / sum_i w_i,    (w_i, stats) = weighter.compute_batch_weights(batch),

logging every numeric entry of `stats` as `sample_weight_<key>`. This module supplies the weighter:
w_i = `pacer.weight` of the batch's frame i, read once from the curated dataset's parquet files and looked
up by the batch's `index` (the same lookup as the `pacer` policy, :mod:`.curated`). ACT, diffusion, pi0...
then train on PACER's trust weights with their own losses and the *raw* actions (the repaired targets
`pacer.action` are not used: `--policy.type=pacer` or `pacer-curate --replace-action` do that).

How it is hooked in, without patching LeRobot's files:

- `--sample_weighting.type` is a plain `str` field of LeRobot's `SampleWeightingConfig` (not a draccus
  choice registry), so `pacer` parses as it is; the rabc-specific fields are ignored.
- `make_sample_weighter` knows only `rabc` and `uniform`, but `lerobot_train.train` imports it from
  `lerobot.utils.sample_weighting` when it runs, after `register_third_party_plugins()` imported this
  plugin. :func:`install` (called by the plugin's `__init__`) replaces that module attribute by a wrapper
  that builds a :class:`PacerWeighter` for `type == "pacer"` and defers to LeRobot's function otherwise.
  It is idempotent. Code that bound `make_sample_weighter` by name before the plugin was imported keeps
  LeRobot's original (see docs/upstream_weighter.md for the registry this works around).
- LeRobot 0.6.1's ACT and diffusion `forward` take no `reduction` argument, so `update_policy` would fail
  on them. For these two the weighter gives the policy *instance* a `forward` with `reduction="none"`
  (:func:`act_per_sample_loss`, :func:`diffusion_per_sample_loss`): per-sample terms whose mean is exactly
  the policy's own loss, so unit weights train exactly like plain ACT / diffusion. `reduction="mean"`
  still runs the policy's own `forward`.
"""

import functools
import inspect
import logging
import types
from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.utils import sample_weighting as lerobot_sample_weighting
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from lerobot.utils.sample_weighting import SampleWeighter, SampleWeightingConfig
from torch import Tensor

from pacer_curate.schema import LOW_TRUST, WEIGHT

from .curated import INDEX, FrameLabels, read_frame_columns, require_columns

PACER = "pacer"
"""The `--sample_weighting.type` served by this module."""
OPTION = f"--sample_weighting.type={PACER}"

PerSampleLoss = Callable[[Any, dict[str, Tensor]], tuple[Tensor, dict]]

INSTALLED = "serves_pacer"
"""Attribute that marks the `make_sample_weighter` wrapper of :func:`install`."""


def weight_stats(weight: Tensor) -> dict[str, float]:
    """Mean, minimum and fraction below LOW_TRUST of weights (logged as `sample_weight_<key>`)."""
    weight = weight.detach().double()
    return {
        "mean_weight": float(weight.mean()),
        "min_weight": float(weight.min()),
        "low_trust_frac": float((weight < LOW_TRUST).float().mean()),
    }


class PacerWeighter(SampleWeighter):
    """w_i = `pacer.weight` of the batch's frame i (the leave-one-out trust weight, Sec. 3.4).

    The weights are used as they are (not renormalised): `update_policy` divides by their sum.
    """

    def __init__(self, dataset_meta: Any, device: torch.device | str):
        require_columns(dataset_meta, [WEIGHT], OPTION)
        frames = read_frame_columns(dataset_meta, [WEIGHT])
        weight = torch.from_numpy(frames[WEIGHT][:, 0])
        if not bool(torch.isfinite(weight).all()) or float(weight.min()) < 0 or float(weight.max()) <= 0:
            raise ValueError(
                f"{WEIGHT} of '{dataset_meta.repo_id}' has negative or non-finite values or is all zero: "
                "re-run pacer-curate"
            )
        self.labels = FrameLabels(frames[INDEX], frames[WEIGHT][:, 0], None).to(device)
        self.dataset_stats = {"num_frames": len(weight), **weight_stats(weight)}
        logging.info(
            "PACER sample weights from %s: %d frames, mean %.3f, min %.3f, %.1f%% below %.2f",
            dataset_meta.root,
            len(weight),
            self.dataset_stats["mean_weight"],
            self.dataset_stats["min_weight"],
            100 * self.dataset_stats["low_trust_frac"],
            LOW_TRUST,
        )

    def compute_batch_weights(self, batch: dict) -> tuple[Tensor, dict]:
        """((B,) weights of the batch's frames, their statistics)."""
        weight, _ = self.labels.gather(batch)
        if weight is None:  # the labels are built with a weight table in __init__
            raise RuntimeError("PacerWeighter's frame labels have no weight table")
        return weight, weight_stats(weight)

    def get_stats(self) -> dict:
        """The statistics over the whole dataset (logged to wandb as `sample_weighting/<key>`)."""
        return {"type": PACER, **self.dataset_stats}


# --- per-sample losses for policies whose forward has no `reduction` (LeRobot 0.6.1) ---------------------
def act_per_sample_loss(policy: Any, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
    """ACT's loss as (B,) per-sample terms l_i whose mean is `ACTPolicy.forward`'s loss.

    ACT (LeRobot 0.6.1): L = sum_valid |a - a_hat| / n_valid + kl_weight * mean_i KL_i, with n_valid the
    number of unpadded (sample, step, dim) entries of the batch. Hence
    l_i = B * sum_{valid entries of i} |a - a_hat| / n_valid + kl_weight * KL_i.
    """
    config = policy.config
    model_batch: dict[str, Any] = batch  # ACT's model takes the camera images as a list
    if config.image_features:
        model_batch = dict(batch)
        model_batch[OBS_IMAGES] = [batch[key] for key in config.image_features]
    actions_hat, (mu, log_sigma_x2) = policy.model(model_batch)
    abs_err = F.l1_loss(batch[ACTION], actions_hat, reduction="none")  # (B, S, d_a)
    valid = ~batch["action_is_pad"].unsqueeze(-1)
    n_valid = (valid.sum() * abs_err.shape[-1]).clamp_min(1)
    per_sample = (abs_err * valid).sum(dim=(1, 2)) * abs_err.shape[0] / n_valid
    info = {"l1_loss": float(per_sample.detach().mean())}
    if config.use_vae and log_sigma_x2 is not None:
        kld = (-0.5 * (1 + log_sigma_x2 - mu.pow(2) - log_sigma_x2.exp())).sum(-1)  # (B,)
        info["kld_loss"] = float(kld.detach().mean())
        per_sample = per_sample + kld * config.kl_weight
    return per_sample, info


def diffusion_per_sample_loss(policy: Any, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
    """Diffusion's denoising loss as (B,) per-sample terms whose mean is `DiffusionPolicy.forward`'s loss.

    Follows `DiffusionPolicy.forward` / `DiffusionModel.compute_loss` of LeRobot 0.6.1 step by step, with
    the same random draws in the same order (image crops, noise, timesteps), and reduces the (B, H, d_a)
    squared errors per sample instead of over the batch.
    """
    config, model = policy.config, policy.diffusion
    batch = dict(batch)
    if config.image_features:
        for key in config.image_features:
            if config.n_obs_steps == 1 and batch[key].ndim == 4:
                batch[key] = batch[key].unsqueeze(1)
        batch[OBS_IMAGES] = torch.stack([batch[key] for key in config.image_features], dim=-4)
    # global conditioning: state, image features (cameras concatenated per step), environment state
    b, s = batch[OBS_STATE].shape[:2]
    cond = [batch[OBS_STATE]]
    if config.image_features:
        images = batch[OBS_IMAGES]  # (B, S, N, C, H, W)
        if config.use_separate_rgb_encoder_per_camera:
            per_camera = [enc(images[:, :, n].flatten(0, 1)) for n, enc in enumerate(model.rgb_encoder)]
            cond.append(torch.cat(per_camera, dim=-1).reshape(b, s, -1))
        else:
            cond.append(model.rgb_encoder(images.flatten(0, 2)).reshape(b, s, -1))
    if config.env_state_feature:
        cond.append(batch[OBS_ENV_STATE])
    global_cond = torch.cat(cond, dim=-1).flatten(start_dim=1)
    # forward diffusion and denoising
    trajectory = batch[ACTION]
    eps = torch.randn(trajectory.shape, device=trajectory.device)
    timesteps = torch.randint(
        low=0, high=model.noise_scheduler.config.num_train_timesteps, size=(b,), device=trajectory.device
    ).long()
    noisy = model.noise_scheduler.add_noise(trajectory, eps, timesteps)
    pred = model.unet(noisy, timesteps, global_cond=global_cond)
    target = {"epsilon": eps, "sample": trajectory}.get(config.prediction_type)
    if target is None:
        raise ValueError(f"Unsupported prediction type {config.prediction_type}")
    loss = F.mse_loss(pred, target, reduction="none")  # (B, H, d_a)
    if config.do_mask_loss_for_padding:
        mask = ~batch["action_is_pad"].unsqueeze(-1)
        n_valid = (mask.sum() * loss.shape[-1]).clamp_min(1)
        per_sample = (loss * mask).sum(dim=(1, 2)) * b / n_valid
    else:
        per_sample = loss.mean(dim=(1, 2))
    return per_sample, {}


PER_SAMPLE_LOSSES: dict[str, PerSampleLoss] = {
    "act": act_per_sample_loss,
    "diffusion": diffusion_per_sample_loss,
}
"""Per-sample losses for LeRobot policies (by `policy.name`) whose `forward` has no `reduction`."""


def has_reduction(policy: Any) -> bool:
    return "reduction" in inspect.signature(policy.forward).parameters


def add_per_sample_loss(policy: Any) -> None:
    """Give `policy` (this instance only) `forward(batch, reduction="none")` if its class lacks it."""
    if has_reduction(policy):
        return
    per_sample_loss = PER_SAMPLE_LOSSES.get(getattr(policy, "name", ""))
    if per_sample_loss is None:
        raise ValueError(
            f"{OPTION} needs policy.forward(batch, reduction='none') (LeRobot's weighted loss calls it), "
            f"which --policy.type={policy.config.type} does not implement: use a policy that does (pi0, "
            f"pi05, smolvla, the pacer_* types) or one the plugin adapts ({', '.join(PER_SAMPLE_LOSSES)})"
        )
    own_forward = policy.forward

    def forward(self: Any, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, Any]:
        if reduction == "none":
            return per_sample_loss(self, batch)
        if reduction != "mean":
            raise ValueError(f"unknown reduction '{reduction}': use 'mean' or 'none'")
        return own_forward(batch)

    policy.forward = types.MethodType(forward, policy)


def make_pacer_weighter(
    config: SampleWeightingConfig,
    policy: Any,
    device: torch.device | str,
    dataset_root: str | None = None,
    dataset_repo_id: str | None = None,
) -> PacerWeighter:
    """The weighter of `--sample_weighting.type=pacer` for the training dataset (local root or cache)."""
    from lerobot.datasets import LeRobotDatasetMetadata

    if config.extra_params:
        raise ValueError(f"{OPTION} takes no extra_params (got {sorted(config.extra_params)})")
    policy_config = getattr(policy, "config", None)
    if getattr(policy_config, "type", None) == "pacer" and getattr(policy_config, "use_weights", False):
        raise ValueError(
            f"--policy.type=pacer already weights its loss by {WEIGHT}; with {OPTION} the weights would "
            "count twice: drop --sample_weighting or pass --policy.use_weights=false"
        )
    if dataset_repo_id is None:
        raise ValueError(f"{OPTION} needs the training dataset: pass --dataset.repo_id (and --dataset.root)")
    dataset_meta = LeRobotDatasetMetadata(dataset_repo_id, root=dataset_root)
    weighter = PacerWeighter(dataset_meta, device)
    add_per_sample_loss(policy)
    return weighter


def install() -> None:
    """Make `lerobot.utils.sample_weighting.make_sample_weighter` build :class:`PacerWeighter` for "pacer".

    Idempotent: the wrapper is marked, and installing again is a no-op.
    """
    original = lerobot_sample_weighting.make_sample_weighter
    if getattr(original, INSTALLED, False):
        return

    @functools.wraps(original)
    def make_sample_weighter(
        config: SampleWeightingConfig | None,
        policy: Any,
        device: torch.device,
        dataset_root: str | None = None,
        dataset_repo_id: str | None = None,
    ) -> SampleWeighter | None:
        if config is not None and config.type == PACER:
            return make_pacer_weighter(config, policy, device, dataset_root, dataset_repo_id)
        return original(config, policy, device, dataset_root=dataset_root, dataset_repo_id=dataset_repo_id)

    setattr(make_sample_weighter, INSTALLED, True)
    lerobot_sample_weighting.make_sample_weighter = make_sample_weighter
