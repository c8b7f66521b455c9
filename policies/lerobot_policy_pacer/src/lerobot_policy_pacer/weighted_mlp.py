"""The MLP policy with a per-frame weighted Huber loss, shared by `pacer`, `pacer_bc` and `pacer_wbc`.

Subclasses only say where the per-frame weights and targets come from (`frame_labels`).
"""

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor

from .configuration_base import PacerBaseConfig
from .curated import reject_replaced_action
from .labels import FrameLabels
from .networks import make_mlp, state_vector


class WeightedMlpPolicy(PreTrainedPolicy):
    """f(x) = MLP(normalised state) -> normalised action; loss (1/B) sum_i w_i Huber(f(x_i) - y_i)."""

    config_class = PacerBaseConfig
    name = "pacer_mlp"

    def __init__(self, config: PacerBaseConfig, dataset_meta=None, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.net = make_mlp(config.state_dim, config.action_dim, config.hidden_dim, config.n_hidden_layers)
        self.labels: FrameLabels | None = None
        if not self.trains_on_repaired_targets:
            reject_replaced_action(dataset_meta, config.type)
        if dataset_meta is not None:
            index, weight, target = self.frame_labels(dataset_meta, dataset_stats)
            if weight is not None or target is not None:
                self.labels = FrameLabels(index, weight, target)

    # --- where weights and targets come from -------------------------------------------------------
    def frame_labels(
        self, dataset_meta, dataset_stats
    ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """(index (N,), weight (N,) or None, normalised target (N, d_a) or None) for every frame.

        None means unit weights / the batch's own (normalised) `action`.
        """
        return None, None, None

    @property
    def needs_labels(self) -> bool:
        return False

    @property
    def trains_on_repaired_targets(self) -> bool:
        """False for the baselines, which must see the executed actions."""
        return False

    # --- LeRobot policy API ----------------------------------------------------------------------------
    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self) -> None:
        """Stateless policy: nothing to clear."""

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, 1, d_a) normalised action (the postprocessor unnormalises it)."""
        self.eval()
        return self.net(state_vector(batch, self.config.state_keys)).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.predict_action_chunk(batch)[:, 0]

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """Weighted Huber loss; `reduction="none"` gives the (B,) per-sample losses w_i * Huber_i."""
        pred = self.net(state_vector(batch, self.config.state_keys))
        weight, target = self._labels_for(batch)
        if target is None:
            target = batch[ACTION].float()
        huber = F.huber_loss(pred, target, reduction="none", delta=self.config.huber_delta).mean(dim=-1)
        per_sample = huber if weight is None else weight * huber
        info = {"huber": float(huber.detach().mean())}
        if weight is not None:
            info["mean_weight"] = float(weight.detach().mean())
        if reduction == "none":
            return per_sample, info
        if reduction != "mean":
            raise ValueError(f"unknown reduction '{reduction}': use 'mean' or 'none'")
        return per_sample.mean(), info

    def _labels_for(self, batch: dict[str, Tensor]) -> tuple[Tensor | None, Tensor | None]:
        if not self.needs_labels:
            return None, None
        if self.labels is None:
            raise ValueError(
                f"--policy.type={self.config.type} was built without the training dataset's metadata, so "
                "it has no per-frame weights/targets: build it with make_policy(cfg, ds_meta=dataset.meta) "
                "(lerobot-train does this)"
            )
        return self.labels.gather(batch)
