"""Tables, heat map and acceptance summary of a regime-grid run (docs/results/regimes.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .grid import CellResult, Row

DEFAULT_ROW = "PACER (recovery)"
PAPER_ROW = "PACER (paper)"


def ratios(cell: CellResult, budget: int, metric: str = "rmse") -> dict[str, float]:
    """Mean over seeds of each row's metric divided by BC's mean over seeds (in the same cell)."""
    values = getattr(cell, metric)[budget]
    bc = values[cell.rows.index("BC")].mean()
    return {row: float(values[i].mean() / bc) for i, row in enumerate(cell.rows)}


def seed_wins(cell: CellResult, budget: int, row: str, metric: str = "rmse") -> int:
    """Seeds on which ``row`` beats BC (paired: the same dataset, initial weights and rollout starts)."""
    values = getattr(cell, metric)[budget]
    return int((values[cell.rows.index(row)] < values[cell.rows.index("BC")]).sum())


def geomean(x: list[float]) -> float:
    return float(math.exp(np.mean(np.log(x)))) if x else float("nan")


def summary(cells: list[CellResult], budget: int, metric: str = "rmse") -> dict[str, dict[str, float]]:
    """Per row: geometric-mean ratio to BC, cells below 1, cells at most the paper's ratio."""
    rows = cells[0].rows
    out: dict[str, dict[str, float]] = {}
    per = [ratios(c, budget, metric) for c in cells]
    for row in rows:
        r = [p[row] for p in per]
        entry = {"geomean": geomean(r), "below_1": sum(v < 1.0 for v in r), "cells": len(r), "max": max(r)}
        if PAPER_ROW in rows:
            entry["le_paper"] = sum(p[row] <= p[PAPER_ROW] for p in per)
        out[row] = entry
    return out


def quality_table(cells: list[CellResult]) -> dict[str, dict[str, float]]:
    """Mean over cells and seeds of each row's label/detection metrics."""
    rows = cells[0].rows
    out: dict[str, dict[str, float]] = {}
    for row in rows:
        keys = sorted({k for c in cells for q in c.quality[row] for k in q})
        out[row] = {k: _nanmean([q.get(k, np.nan) for c in cells for q in c.quality[row]]) for k in keys}
    return out


def _nanmean(values: list[float]) -> float:
    arr = np.asarray(values, dtype=float)
    return float(np.nanmean(arr)) if np.isfinite(arr).any() else float("nan")


def heat_map(cells: list[CellResult], budgets: tuple[int, ...], path: Path, title: str) -> None:
    """log2(RMSE ratio to BC), rows x cells, one panel per budget."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in cells[0].rows if r != "BC"]
    size = (max(8.0, 3.0 + 0.62 * len(cells)), 1.5 + 0.42 * len(rows) * len(budgets))
    fig, axes = plt.subplots(len(budgets), 1, figsize=size, layout="constrained")
    axes = np.atleast_1d(axes)
    for ax, b in zip(axes, budgets, strict=True):
        per = [ratios(c, b) for c in cells]
        grid = np.array([[p[r] for p in per] for r in rows])
        im = ax.imshow(np.log2(grid), cmap="RdBu_r", vmin=-2.5, vmax=2.5, aspect="auto")
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=6.5)
        ax.set_yticks(range(len(rows)), rows, fontsize=7)
        ax.set_xticks(range(len(cells)), [c.regime.name for c in cells], rotation=40, ha="right", fontsize=7)
        ax.set_title(f"rollout RMSE / BC's, {b} optimiser steps (blue: better than BC)", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.02, pad=0.01, label="log2 ratio")
    fig.suptitle(title, fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def ratio_table(cells: list[CellResult], budget: int, metric: str = "rmse") -> list[str]:
    rows = cells[0].rows
    head = "| cell | BC " + metric + " (m) | " + " | ".join(r for r in rows if r != "BC") + " |"
    lines = [head, "|---|---|" + "---|" * (len(rows) - 1)]
    for c in cells:
        r = ratios(c, budget, metric)
        bc = getattr(c, metric)[budget][rows.index("BC")].mean()
        best = min(v for k, v in r.items() if k != "BC")
        cols = [("**" + _fmt(r[k]) + "**") if r[k] == best else _fmt(r[k]) for k in rows if k != "BC"]
        lines.append(f"| {c.regime.name} | {bc:.4f} | " + " | ".join(cols) + " |")
    return lines


def summary_lines(cells: list[CellResult], budgets: tuple[int, ...], label: str) -> list[str]:
    rows = cells[0].rows
    lines = [
        f"| row ({label}) | "
        + " | ".join(f"geomean {b} | <1 at {b} | <= paper at {b}" for b in budgets)
        + " |",
        "|---|" + "---|---|---|" * len(budgets),
    ]
    sums = {b: summary(cells, b) for b in budgets}
    for row in rows:
        if row == "BC":
            continue
        cols = []
        for b in budgets:
            s = sums[b][row]
            cols += [
                _fmt(s["geomean"]),
                f"{s['below_1']}/{s['cells']}",
                f"{s.get('le_paper', 0)}/{s['cells']}",
            ]
        lines.append(f"| {row} | " + " | ".join(cols) + " |")
    return lines


AGREEMENT_ROWS = (DEFAULT_ROW, PAPER_ROW, "Oracle (clean command)")
"""Rows of the seed-agreement table: the default, the paper and the best a curation could do."""


def agreement_lines(cells: list[CellResult], budgets: tuple[int, ...]) -> list[str]:
    """Per cell and budget, on how many seeds each row of :data:`AGREEMENT_ROWS` beats BC.

    A cell whose oracle does not beat BC on every seed cannot show a curation's gain with this many seeds:
    its ratio to BC is decided by the seed-to-seed spread of the closed loop.
    """
    rows = [r for r in AGREEMENT_ROWS if r in cells[0].rows]
    n, m = len(cells[0].seeds), len(cells)
    lines = []
    for b in budgets:
        clear = {r: sum(seed_wins(c, b, r) == n for c in cells) for r in rows}
        others = "; ".join(f"{r}: {clear[r]}/{m}" for r in rows[:-1])
        lines.append(
            f"- {b} steps: the {rows[-1]} row beats BC on all {n} seeds in {clear[rows[-1]]}/{m} cells; "
            f"{others}."
        )
    head = " | ".join(f"{r}, {b}" for b in budgets for r in rows)
    lines += ["", f"| cell | {head} |", "|---|" + "---|" * (len(rows) * len(budgets))]
    for c in cells:
        cols = [f"{seed_wins(c, b, r)}/{n}" for b in budgets for r in rows]
        lines.append(f"| {c.regime.name} | " + " | ".join(cols) + " |")
    return lines


def quality_lines(cells: list[CellResult]) -> list[str]:
    q = quality_table(cells)
    keys = [
        ("auroc", "AUROC"),
        ("precision", "precision"),
        ("recall", "recall"),
        ("w_clean_low", "clean w<0.5"),
        ("label_err_clean", "label err clean (m/s)"),
        ("label_err_slip", "label err slip (m/s)"),
        ("gain_retention", "gain retention"),
    ]
    lines = ["| row | " + " | ".join(k[1] for k in keys) + " |", "|---|" + "---|" * len(keys)]
    for row, vals in q.items():
        lines.append(f"| {row} | " + " | ".join(_fmt(vals.get(k, float("nan")), 3) for k, _ in keys) + " |")
    return lines


def rows_lines(rows: tuple[Row, ...]) -> list[str]:
    return [f"- **{r.name}**: {r.describe()}" for r in rows]
