"""Per-frame PACER columns of a curated dataset, looked up by the batch's global frame `index`.

LeRobot's preprocessor keeps only `observation.*`, `action`, `index`, `episode_index`, `task*` and
`*_is_pad` keys, so `pacer.weight` / `pacer.action` never reach `policy.forward` through the batch.
Instead the policies (and the `--sample_weighting.type=pacer` weighter) read these columns from the
dataset's parquet files once, when they are built (`make_policy` passes `dataset_meta` both for a fresh
policy and for `--policy.path` / `--resume`), keep them in dense tables (:class:`FrameLabels`) and gather
them by the batch's `index`, which the preprocessor keeps.

Column names and the arrow -> numpy conversion come from :mod:`pacer_curate.schema` (docs/CONTRACT.md).
"""

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from lerobot.processor import (
    NormalizerProcessorStep,
    policy_action_to_transition,
    transition_to_policy_action,
)
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from pacer_curate.schema import RAW, column_to_numpy

INDEX, EPISODE = "index", "episode_index"
"""LeRobot's global frame index and episode index columns (kept in the batch by the preprocessor)."""


def missing_columns_message(option: str, repo_id: str, missing: list[str]) -> str:
    """One-line error for a dataset that was not curated; `option` is e.g. "--policy.type=pacer"."""
    return (
        f"{option} needs the curated column(s) {', '.join(missing)}, which dataset "
        f"'{repo_id}' does not have: run `pacer-curate {repo_id} {repo_id}_pacer` first and train on "
        "the curated output"
    )


def require_columns(dataset_meta: Any, columns: list[str], option: str) -> None:
    """Raise a clear `ValueError` unless every column is a feature of the dataset."""
    missing = [c for c in columns if c not in dataset_meta.features]
    if missing:
        raise ValueError(missing_columns_message(option, dataset_meta.repo_id, missing))


def reject_replaced_action(dataset_meta: Any, policy_type: str) -> None:
    """Baselines train on the executed actions: refuse a `pacer-curate --replace-action` output."""
    if dataset_meta is not None and RAW in dataset_meta.features:
        raise ValueError(
            f"dataset '{dataset_meta.repo_id}' was curated with --replace-action, so its `action` holds "
            f"PACER's repaired targets and --policy.type={policy_type} would not train on the executed "
            "actions: train the baseline on a curation without --replace-action (or on the raw dataset)"
        )


def read_frame_columns(dataset_meta: Any, columns: list[str]) -> dict[str, np.ndarray]:
    """`columns` (plus `index`, `episode_index`) of every frame of a local LeRobot v3 dataset.

    Reads only these columns of `data/*/*.parquet` (never the images or videos). Returns (N, d) float64
    arrays sorted by the global frame `index`; `index` and `episode_index` as (N,) int64.
    """
    data_dir = Path(dataset_meta.root) / "data"
    files = sorted(data_dir.glob("*/*.parquet"))
    if not files:
        raise ValueError(f"no parquet data files under {data_dir}: is --dataset.root a LeRobot v3 dataset?")
    wanted = list(dict.fromkeys([INDEX, EPISODE, *columns]))
    table = pa.concat_tables([pq.read_table(f, columns=wanted) for f in files])
    out = {key: column_to_numpy(table[key], key) for key in wanted}
    order = np.argsort(out[INDEX][:, 0], kind="stable")
    out = {key: value[order] for key, value in out.items()}
    out[INDEX] = out[INDEX][:, 0].astype(np.int64)
    out[EPISODE] = out[EPISODE][:, 0].astype(np.int64)
    return out


def normalise_like_action(values: np.ndarray, config: Any, dataset_stats: dict | None) -> np.ndarray:
    """Normalise `values` with the dataset's `action` statistics, exactly as the preprocessor does.

    Runs LeRobot's own `NormalizerProcessorStep` (the preprocessor's normalisation step) on `values` as if
    they were the policy's action.
    """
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
    transition = step(policy_action_to_transition(torch.as_tensor(values, dtype=torch.float32)))
    return transition_to_policy_action(transition).numpy()


def scatter_by_index(index: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense table `table[index] = values` over 0..max(index), with a mask of the filled rows."""
    size = int(index.max()) + 1
    table = np.zeros((size, *values.shape[1:]), dtype=values.dtype)
    filled = np.zeros(size, dtype=bool)
    table[index] = values
    filled[index] = True
    return table, filled


class FrameLabels(nn.Module):
    """Dense per-frame tables (weight, normalised target) indexed by the dataset's `index` column.

    The tables are non-persistent buffers: they follow the policy to its device but are not written
    to `model.safetensors` (they belong to the training dataset, which is re-read on `--resume`).
    """

    # the buffers registered in __init__ (`weight` and `target` only where their table is given)
    weight: Tensor
    target: Tensor
    filled: Tensor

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
        """(weight (B,), target (B, d_a)) of the batch's frames; None where there is no table."""
        if INDEX not in batch:
            raise KeyError(
                "the batch has no `index` key, needed to look up pacer.weight/pacer.action: train with "
                "lerobot-train on a LeRobot dataset (the preprocessor keeps `index`)"
            )
        index = batch[INDEX].reshape(-1).long().to(self.filled.device)
        if int(index.max()) >= len(self.filled) or not bool(self.filled[index].all()):
            raise IndexError(
                "batch frame indices are not in the dataset the policy was built with: build the policy "
                "with the training dataset's metadata (make_policy(cfg, ds_meta=dataset.meta))"
            )
        weight = self.weight[index] if self.has_weight else None
        target = self.target[index] if self.has_target else None
        return weight, target
