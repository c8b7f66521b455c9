"""Weighted-BC baseline (Appendix A.1): raw actions, one weight per demo from its corruption mass."""

import numpy as np

from .configuration_pacer_wbc import PacerWbcConfig
from .curated import CORRUPTED_KEY, EPISODE_KEY, WEIGHT_KEY, missing_columns_message, read_frame_columns
from .weighted_mlp import WeightedMlpPolicy


def demo_weights(
    episode_index: np.ndarray, corruption: np.ndarray, min_weight: float
) -> tuple[np.ndarray, dict[int, float]]:
    """Per-frame weight w_i = max(1 - m_i, min_weight), m_i = mean corruption of the frame's demo i.

    Returns the (N,) frame weights and the {episode: mass} map.
    """
    episodes, inverse = np.unique(episode_index, return_inverse=True)
    mass = np.bincount(inverse, weights=corruption) / np.bincount(inverse)
    weight = np.maximum(1.0 - mass, min_weight)
    return weight[inverse], {int(e): float(m) for e, m in zip(episodes, mass, strict=True)}


class PacerWbcPolicy(WeightedMlpPolicy):
    """L = (1/B) sum_i w_{demo(i)} * Huber(f(x_i) - a_i)."""

    config_class = PacerWbcConfig
    name = "pacer_wbc"

    @property
    def needs_labels(self) -> bool:
        return True

    def corruption_column(self, dataset_meta) -> str:
        """The column the corruption mass is computed from, per `corruption_source`."""
        source = self.config.corruption_source
        has_truth = CORRUPTED_KEY in dataset_meta.features
        has_trust = WEIGHT_KEY in dataset_meta.features
        if source == "ground_truth" or (source == "auto" and has_truth):
            if not has_truth:
                raise ValueError(
                    f"corruption_source=ground_truth but '{dataset_meta.repo_id}' has no {CORRUPTED_KEY} "
                    "column: use --policy.corruption_source=pacer on a pacer-curate output"
                )
            return CORRUPTED_KEY
        if not has_trust:
            raise ValueError(
                missing_columns_message(self.config.type, dataset_meta.repo_id, [WEIGHT_KEY])
                + f" (or provide a {CORRUPTED_KEY} column)"
            )
        return WEIGHT_KEY

    def frame_labels(self, dataset_meta, dataset_stats):
        column = self.corruption_column(dataset_meta)
        frames = read_frame_columns(dataset_meta, [column])
        values = frames[column][:, 0]
        corruption = values if column == CORRUPTED_KEY else 1.0 - values
        weight, self.demo_mass = demo_weights(frames[EPISODE_KEY], corruption, self.config.min_demo_weight)
        return frames["index"], weight, None
