"""Per-frame loss weights and targets of a policy, gathered by the batch's global frame `index`."""

import numpy as np
import torch
from lerobot.processor import NormalizerProcessorStep
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from .curated import INDEX_KEY, scatter_by_index


def normalise_like_action(values: np.ndarray, config, dataset_stats) -> np.ndarray:
    """Normalise `values` with the dataset's `action` statistics, exactly as the preprocessor does."""
    if dataset_stats is None or ACTION not in dataset_stats:
        raise ValueError(
            "the dataset has no `action` statistics (meta/stats.json), needed to normalise pacer.action "
            "like the action: recompute the dataset stats"
        )
    step = NormalizerProcessorStep(
        features={ACTION: config.output_features[ACTION]},
        norm_map=config.normalization_mapping,
        stats=dataset_stats,
    )
    tensor = torch.as_tensor(values, dtype=torch.float32)
    return step._normalize_action(tensor, inverse=False).numpy()


class FrameLabels(nn.Module):
    """Dense per-frame tables (weight, normalised target) indexed by the dataset's `index` column.

    The tables are non-persistent buffers: they follow the policy to its device but are not written
    to `model.safetensors` (they belong to the training dataset, which is re-read on `--resume`).
    """

    def __init__(self, index: np.ndarray, weight: np.ndarray | None, target: np.ndarray | None):
        super().__init__()
        self.has_weight = weight is not None
        self.has_target = target is not None
        filled = None
        if weight is not None:
            table, filled = scatter_by_index(index, weight.reshape(-1).astype(np.float32))
            self.register_buffer("weight", torch.from_numpy(table), persistent=False)
        if target is not None:
            table, filled = scatter_by_index(index, target.astype(np.float32))
            self.register_buffer("target", torch.from_numpy(table), persistent=False)
        if filled is None:
            filled = scatter_by_index(index, np.ones(len(index), dtype=bool))[1]
        self.register_buffer("filled", torch.from_numpy(filled), persistent=False)

    def gather(self, batch: dict[str, Tensor]) -> tuple[Tensor | None, Tensor | None]:
        """(weight (B,), target (B, d_a)) of the batch's frames; None where the policy has no table."""
        if INDEX_KEY not in batch:
            raise KeyError(
                "the batch has no `index` key, needed to look up pacer.weight/pacer.action: train with "
                "lerobot-train on a LeRobot dataset (the preprocessor keeps `index`)"
            )
        index = batch[INDEX_KEY].reshape(-1).long().to(self.filled.device)
        if int(index.max()) >= len(self.filled) or not bool(self.filled[index].all()):
            raise IndexError(
                "batch frame indices are not in the dataset the policy was built with: build the policy "
                "with the training dataset's metadata (make_policy(cfg, ds_meta=dataset.meta))"
            )
        weight = self.weight[index] if self.has_weight else None
        target = self.target[index] if self.has_target else None
        return weight, target
