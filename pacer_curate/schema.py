"""The public contract of a curated dataset, in one torch-free module (see docs/CONTRACT.md).

Column names, the low-trust threshold, the ``meta/pacer/*`` paths and the one arrow -> numpy converter that
every reader of this project uses (the CLI, the viewers, the policy plugin, the recipes). LeRobot's own
layout constants (``DEFAULT_DATA_PATH``, ``INFO_PATH``...) are re-exported lazily from
``lerobot.datasets.utils`` rather than copied: importing that module loads torch, which ``--help`` and the
readers must not pay for.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # numpy and pyarrow load in the converter: --help imports this module and needs neither
    import numpy as np
    import pyarrow as pa

PHASE = "pacer.phase"
"""tau in [0, 1]: the learned task phase of each frame (Sec. 3.2)."""
WEIGHT = "pacer.weight"
"""w in [w_min, 1]: the leave-one-out trust weight of each frame (Sec. 3.4)."""
TARGET = "pacer.action"
"""y*: the repaired action label (Sec. 3.5)."""
RAW = "pacer.action_raw"
"""The original action, kept here when ``--replace-action`` writes y* into ``action``."""
PACER_COLUMNS = (PHASE, WEIGHT, TARGET)
"""The columns ``pacer-curate IN OUT`` adds; a dataset without them is not curated."""
CORRUPTED = "ground_truth.corrupted"
"""Ground-truth mask of planted corruptions (synthetic and recipe datasets only)."""
STATE, ACTION = "observation.state", "action"
"""LeRobot's default state and action feature names."""

LOW_TRUST = 0.5
"""Frames with w below this count as down-weighted (summaries, warnings, viewers, detection metrics)."""
HIGH_TRUST = 0.9
"""Frames with w at or above this count as trusted: the run record says how far their labels moved."""
LABEL_MOVED = 0.01
"""A label counts as moved when ||y* - a|| exceeds this fraction of the mean ||a|| (the run record)."""
POSITION_TARGET_RATIO = 0.2
"""``--action-frame auto`` takes the actions for position targets of the state (and curates a - x) when
median ||a - x|| is below this fraction of median ||x - median x|| (pacer_curate/frame.py)."""

META_DIR = "meta/pacer"
CURATION_PATH = f"{META_DIR}/curation.json"
"""The run record: tool version, input fingerprint, hyperparameters, summary, per-episode trust."""
RIBBON_PATH = f"{META_DIR}/ribbon.parquet"
"""The ribbon tokens, one row per (group, bin)."""

_LEROBOT_LAYOUT = (
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_DATA_FILE_SIZE_IN_MB",
    "DEFAULT_DATA_PATH",
    "DEFAULT_EPISODES_PATH",
    "DEFAULT_TASKS_PATH",
    "DEFAULT_VIDEO_PATH",
    "INFO_PATH",
    "STATS_PATH",
    "LEGACY_EPISODES_PATH",
    "LEGACY_EPISODES_STATS_PATH",
    "LEGACY_TASKS_PATH",
)


def __getattr__(name: str) -> Any:
    if name in _LEROBOT_LAYOUT:  # lazy: lerobot.datasets.utils imports torch
        import lerobot.datasets.utils as lerobot_utils

        return getattr(lerobot_utils, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def action_columns(names: Collection[str]) -> tuple[str, str]:
    """The (demonstrated action, repaired target y*) columns of a curated dataset with columns ``names``.

    ``--replace-action`` writes y* into ``action`` and keeps the demonstrated action in :data:`RAW`.
    """
    return (RAW, ACTION) if RAW in names else (ACTION, TARGET)


def column_to_numpy(column: pa.ChunkedArray | pa.Array, name: str = "column") -> np.ndarray:
    """A scalar or fixed/variable list arrow column as an (N, d) float64 array.

    Raises ValueError (one line naming ``name``) for null rows or rows of different lengths.
    """
    import numpy as np
    import pyarrow as pa

    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(arr)
    kind = arr.type
    if pa.types.is_fixed_size_list(kind) or pa.types.is_list(kind) or pa.types.is_large_list(kind):
        if arr.null_count:
            raise ValueError(f"{name} has {arr.null_count} null rows; fill or drop those frames")
        flat = arr.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        if n and flat.size % n:
            raise ValueError(f"{name} has rows of different lengths; every frame needs the same dimension")
        return flat.reshape(n, -1 if n else 0)
    return arr.to_numpy(zero_copy_only=False).astype(np.float64).reshape(n, 1)
