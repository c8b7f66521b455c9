"""How well low trust finds known corruptions, and how far the repair moved the labels (not in the paper;
users ask for both)."""

from __future__ import annotations

import numpy as np


# hand-written: importing sklearn.metrics takes ~1.3 s; the same AUROC (a test compares it with roc_auc_score)
def auroc(truth: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` for the binary labels ``truth`` (``roc_auc_score``'s value).

    The Mann-Whitney U statistic over ``n_pos * n_neg``: the fraction of (positive, negative) pairs that the
    score orders correctly, a tie counting one half (average ranks), in exact integer arithmetic. NaN for a
    single class (``roc_auc_score`` warns and returns NaN); a ValueError for a non-finite score (as its).
    """
    truth = np.asarray(truth).ravel().astype(bool)
    score = np.asarray(score, dtype=np.float64).ravel()
    if truth.shape != score.shape:
        raise ValueError(f"truth has {truth.size} values but score has {score.size}")
    if not np.isfinite(score).all():
        raise ValueError("score contains NaN or infinity")
    n_pos = int(truth.sum())
    n_neg = truth.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    _, inverse = np.unique(score, return_inverse=True)
    neg = np.bincount(inverse[~truth], minlength=inverse.max() + 1).astype(np.int64)
    pos = np.bincount(inverse[truth], minlength=neg.size).astype(np.int64)
    neg_below = np.cumsum(neg) - neg  # negatives scored strictly lower than each distinct score
    twice_u = int(np.sum(pos * (2 * neg_below + neg)))  # 2U: a tied pair counts 1 of 2
    return twice_u / (2 * n_pos * n_neg)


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
    area = auroc(truth, 1.0 - weight) if both_classes else float("nan")
    return {
        "auroc": area,
        "precision": float(precision),
        "recall": float(recall),
        "threshold": float(threshold),
        "flagged_fraction": float(flagged.mean()) if weight.size else float("nan"),
        "corrupted_fraction": float(truth.mean()) if truth.size else float("nan"),
    }


def label_distance(action: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """(||y* - a|| per frame, mean ||a||) of repaired labels y* (``target``) and recorded actions a, in
    blocks of rows, so no (N, d) temporary is made."""
    from pacer_curate.repair import row_blocks

    n = len(action)
    change, speed = np.empty(n), np.empty(n)
    for rows in row_blocks(*np.shape(action)):
        a = np.asarray(action[rows], dtype=np.float64)
        speed[rows] = np.linalg.norm(a, axis=1)
        change[rows] = np.linalg.norm(np.asarray(target[rows], dtype=np.float64) - a, axis=1)
    return change, float(speed.mean()) if n else 0.0


def label_change(
    change: np.ndarray, scale: float, weight: np.ndarray, trusted: float, moved: float
) -> dict[str, float | None]:
    """How far the repaired labels are from the recorded actions (:func:`label_distance`'s ``change`` and
    ``scale``), relative to the mean ||a||: the mean ||y* - a|| over all frames (``label_change``) and over
    the frames with w >= ``trusted`` (``label_change_trusted``, None without such frames: what the repair
    costs labels it has no evidence against), and the fraction of frames with ||y* - a|| > ``moved`` x
    mean ||a|| (``frac_labels_moved``). All 0 when every action is zero.
    """
    if scale == 0.0:
        return {"label_change": 0.0, "label_change_trusted": 0.0, "frac_labels_moved": 0.0}
    keep = np.asarray(weight).ravel() >= trusted
    return {
        "label_change": float(change.mean()) / scale,
        "label_change_trusted": float(change[keep].mean()) / scale if keep.any() else None,
        "frac_labels_moved": float(np.mean(change > moved * scale)),
    }


def describe_label_change(summary: dict) -> str | None:
    """The run record's label-change figures (:func:`label_change`) as one line for people (the CLI's
    summary table, OUT's dataset card); None for records written before they existed."""
    if "label_change" not in summary:
        return None
    trusted = summary["label_change_trusted"]
    on_trusted = "" if trusted is None else f", {trusted:.1%} where w >= {summary['high_weight_threshold']}"
    return (
        f"{summary['label_change']:.1%} of the mean action norm on average{on_trusted}; "
        f"{summary['frac_labels_moved']:.0%} of frames moved by more than "
        f"{summary['label_moved_threshold']:.0%}"
    )
