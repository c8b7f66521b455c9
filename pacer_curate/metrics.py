"""How well low trust finds known corruptions (not in the paper; users ask for it)."""

from __future__ import annotations

import numpy as np
from sklearn.metrics import roc_auc_score


def detection_metrics(weight: np.ndarray, corrupted: np.ndarray, threshold: float = 0.5) -> dict[str, float]:
    """Compare trust weights with a ground-truth corruption mask.

    A frame is *flagged* when ``weight < threshold``. AUROC scores ``1 - weight`` against the mask
    (NaN when the mask has a single class).
    """
    weight = np.asarray(weight, dtype=np.float64).ravel()
    truth = np.asarray(corrupted).ravel().astype(bool)
    if weight.shape != truth.shape:
        raise ValueError(f"weight has {weight.size} frames but corrupted has {truth.size}")
    flagged = weight < threshold
    tp = int(np.sum(flagged & truth))
    precision = tp / flagged.sum() if flagged.any() else float("nan")
    recall = tp / truth.sum() if truth.any() else float("nan")
    both_classes = 0 < truth.sum() < truth.size
    auroc = float(roc_auc_score(truth, 1.0 - weight)) if both_classes else float("nan")
    return {
        "auroc": auroc,
        "precision": float(precision),
        "recall": float(recall),
        "threshold": float(threshold),
        "flagged_fraction": float(flagged.mean()) if weight.size else float("nan"),
        "corrupted_fraction": float(truth.mean()) if truth.size else float("nan"),
    }
