"""Per-frame PACER columns read from a curated dataset and looked up by the global frame `index`.

LeRobot's preprocessor keeps only `observation.*`, `action`, `index`, `episode_index`, `task*` and
`*_is_pad` keys, so `pacer.weight` / `pacer.action` never reach `policy.forward` through the batch.
Instead the policy reads these columns from the dataset's parquet files when it is built
(`make_policy` passes `dataset_meta` both for a fresh policy and for `--policy.path` / `--resume`),
and gathers them by the batch's `index` (which the preprocessor keeps).
"""

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

WEIGHT_KEY = "pacer.weight"
TARGET_KEY = "pacer.action"
CORRUPTED_KEY = "ground_truth.corrupted"
RAW_ACTION_KEY = "pacer.action_raw"
INDEX_KEY = "index"
EPISODE_KEY = "episode_index"


def missing_columns_message(policy_type: str, repo_id: str, missing: list[str]) -> str:
    """One-line error for a dataset that was not curated."""
    return (
        f"--policy.type={policy_type} needs the curated column(s) {', '.join(missing)}, which dataset "
        f"'{repo_id}' does not have: run `pacer-curate {repo_id} {repo_id}_pacer` first and train on "
        "the curated output"
    )


def require_columns(dataset_meta, columns: list[str], policy_type: str) -> None:
    """Raise a clear `ValueError` unless every column is a feature of the dataset."""
    missing = [c for c in columns if c not in dataset_meta.features]
    if missing:
        raise ValueError(missing_columns_message(policy_type, dataset_meta.repo_id, missing))


def reject_replaced_action(dataset_meta, policy_type: str) -> None:
    """Baselines train on the executed actions: refuse a `pacer-curate --replace-action` output."""
    if dataset_meta is not None and RAW_ACTION_KEY in dataset_meta.features:
        raise ValueError(
            f"dataset '{dataset_meta.repo_id}' was curated with --replace-action, so its `action` holds "
            f"PACER's repaired targets and --policy.type={policy_type} would not train on the executed "
            "actions: train the baseline on a curation without --replace-action (or on the raw dataset)"
        )


def _column_to_numpy(column: pa.ChunkedArray) -> np.ndarray:
    """A parquet column (scalar or fixed-size list per row) as a (rows, width) float64 array."""
    array = column.combine_chunks()
    if (
        pa.types.is_list(array.type)
        or pa.types.is_fixed_size_list(array.type)
        or pa.types.is_large_list(array.type)
    ):
        flat = pc.list_flatten(array).to_numpy(zero_copy_only=False)
        return np.asarray(flat, dtype=np.float64).reshape(len(array), -1)
    return np.asarray(array.to_numpy(zero_copy_only=False), dtype=np.float64).reshape(len(array), 1)


def read_frame_columns(dataset_meta, columns: list[str]) -> dict[str, np.ndarray]:
    """Read `columns` (plus `index`, `episode_index`) for every frame of a local LeRobot v3 dataset.

    Returns arrays sorted by the global frame `index`.
    """
    files = sorted((Path(dataset_meta.root) / "data").rglob("*.parquet"))
    if not files:
        raise ValueError(
            f"no parquet data files under {Path(dataset_meta.root) / 'data'}: is --dataset.root a "
            "LeRobot v3 dataset?"
        )
    wanted = list(dict.fromkeys([INDEX_KEY, EPISODE_KEY, *columns]))
    table = pa.concat_tables([pq.read_table(f, columns=wanted) for f in files])
    out = {key: _column_to_numpy(table[key]) for key in wanted}
    order = np.argsort(out[INDEX_KEY][:, 0], kind="stable")
    out = {key: value[order] for key, value in out.items()}
    out[INDEX_KEY] = out[INDEX_KEY][:, 0].astype(np.int64)
    out[EPISODE_KEY] = out[EPISODE_KEY][:, 0].astype(np.int64)
    return out


def scatter_by_index(index: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense table `table[index] = values` over 0..max(index), with a mask of the filled rows."""
    size = int(index.max()) + 1
    table = np.zeros((size, *values.shape[1:]), dtype=values.dtype)
    filled = np.zeros(size, dtype=bool)
    table[index] = values
    filled[index] = True
    return table, filled
