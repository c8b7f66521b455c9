"""PACER policy: weighted Huber BC on the repaired targets y* = `pacer.action`, w = `pacer.weight`."""

import numpy as np

from .configuration_pacer import PacerConfig
from .curated import TARGET_KEY, WEIGHT_KEY, read_frame_columns, require_columns
from .labels import normalise_like_action
from .weighted_mlp import WeightedMlpPolicy


class PacerPolicy(WeightedMlpPolicy):
    """L = (1/B) sum_i w_i * Huber(f(x_i) - y*_i) (paper Sec. 3.5), y* normalised like the action."""

    config_class = PacerConfig
    name = "pacer"

    @property
    def needs_labels(self) -> bool:
        return self.config.use_weights or self.config.use_repaired_targets

    @property
    def trains_on_repaired_targets(self) -> bool:
        return True

    def frame_labels(self, dataset_meta, dataset_stats):
        columns = ([WEIGHT_KEY] if self.config.use_weights else []) + (
            [TARGET_KEY] if self.config.use_repaired_targets else []
        )
        if not columns:
            return None, None, None
        require_columns(dataset_meta, columns, self.config.type)
        frames = read_frame_columns(dataset_meta, columns)
        weight = frames.get(WEIGHT_KEY)
        if weight is not None:
            weight = weight[:, 0]
            if not np.all(np.isfinite(weight)) or weight.min() < 0:
                raise ValueError(
                    f"{WEIGHT_KEY} of '{dataset_meta.repo_id}' has negative or non-finite values: "
                    "re-run pacer-curate"
                )
        target = frames.get(TARGET_KEY)
        if target is not None:
            if target.shape[1] != self.config.action_dim:
                raise ValueError(
                    f"{TARGET_KEY} has {target.shape[1]} dims but action has {self.config.action_dim}: "
                    "re-run pacer-curate on this dataset"
                )
            target = normalise_like_action(target, self.config, dataset_stats)
        return frames["index"], weight, target
