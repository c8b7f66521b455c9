"""docs/results/regimes.md: the report of a regime-grid run, with its heat map."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

from recipes.machine import describe_machine

from .grid import BUDGETS, TUNE_CELLS, TUNE_SEEDS, WORKSPACE_MARGIN, CellResult, Row
from .report import (
    DEFAULT_ROW,
    agreement_lines,
    heat_map,
    quality_lines,
    ratio_table,
    ratios,
    rows_lines,
    summary,
    summary_lines,
)


def acceptance_lines(cells: list[CellResult], budgets: tuple[int, ...], label: str) -> list[str]:
    """The issue's acceptance numbers for the default row on ``cells``."""
    if not cells or DEFAULT_ROW not in cells[0].rows:
        return []
    lines = [f"On {label} ({len(cells)} cells):", ""]
    for b in budgets:
        s = summary(cells, b)[DEFAULT_ROW]
        worst = max(cells, key=lambda c: ratios(c, b)[DEFAULT_ROW])
        lines.append(
            f"- {b} steps: geometric mean RMSE/BC {s['geomean']:.2f} (target <= 0.5: "
            f"{'met' if s['geomean'] <= 0.5 else 'NOT met'}); below 1 in {s['below_1']}/{s['cells']} cells "
            f"(target: all: {'met' if s['below_1'] == s['cells'] else 'NOT met'}; worst "
            f"{ratios(worst, b)[DEFAULT_ROW]:.2f} in '{worst.regime.name}'); at most paper-PACER's in "
            f"{s.get('le_paper', 0)}/{s['cells']} (target >= 80%: "
            f"{'met' if s.get('le_paper', 0) >= 0.8 * s['cells'] else 'NOT met'})."
        )
    return lines + [""]


CHECK_TABLES: tuple[tuple[str, str, str, Callable[[dict], str]], ...] = (
    (
        "clean",
        "data",
        "Clean data (no slips): fraction of frames with w >= 0.9 (target >= 0.95), time phase; "
        "`synthetic.make_demos` is the project's generator (10 demos, seeds 11-13), `regime simulator` this "
        "recipe's (base cell without slips). In brackets, where the run measured it: how far the repair "
        "moves the labels, mean ||y* - a|| / mean ||a|| (do no harm: near 0).",
        lambda c: f"{c['w>=0.9']:.3f}" + (f" ({c['label change']:.3f})" if "label change" in c else ""),
    ),
    (
        "detection",
        "set",
        "Detection of the planted segments of `synthetic.make_demos(n_demos=N, dim=2, seed=11..13)` (seeds "
        "not used for tuning; the 200-demo set uses seed 11 only), time phase: AUROC of 1 - w "
        "(target >= 0.90) / precision / recall of w < 0.5.",
        lambda c: f"{c['auroc']:.3f} / {c['precision']:.2f} / {c['recall']:.2f}",
    ),
    (
        "real_like",
        "recording",
        "Real-like clean recordings, time phase: fraction of frames with w < 0.5 (target <= 0.15). In "
        "brackets, where the run measured it: the labels' error against the operator's noise-free command, "
        "mean ||y* - c|| over the recorded labels' mean ||a - c|| (do no harm: at most about 1; above 1 the "
        "repair moved clean labels away from what the operator meant, toward the other demos).",
        lambda c: f"{c['w<0.5']:.3f}" + (f" ({c['label error']:.2f})" if "label error" in c else ""),
    ),
)
"""The tables of the checks section: (section of a check's results, row header, caption, cell format)."""


def check_table(
    checks: dict, names: list[str], section: str, header: str, caption: str, cell: Callable[[dict], str]
) -> list[str]:
    """A captioned table of one section of ``checks``: a row per entry, a column per check run ``names``."""
    lines = [caption, "", f"| {header} | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key in checks[names[0]][section]:
        lines.append(f"| {key} | " + " | ".join(cell(checks[n][section][key]) for n in names) + " |")
    return lines


def checks_lines(checks: dict) -> list[str]:
    """The report's "Checks without training" section (empty without checks)."""
    if not checks:
        return []
    names = [k for k in checks if k != "seconds"]
    lines = ["## Checks without training"]
    for table in CHECK_TABLES:
        lines += ["", *check_table(checks, names, *table)]
    return lines + [""]


def write_report(
    cells: list[CellResult],
    checks: dict,
    out: Path,
    *,
    rows: tuple[Row, ...],
    budgets: tuple[int, ...] = BUDGETS,
    seeds: tuple[int, ...],
    command: str,
    wall: float,
    grid_seconds: float,
    quick: bool = False,
    notes: str = "",
) -> None:
    """Write the markdown report and the heat map PNG next to it."""
    png = out.with_suffix(".png")
    main = [c for c in cells if c.regime.corrupted_fraction > 0]
    sanity = [c for c in cells if c.regime.corrupted_fraction == 0]
    held_out = [c for c in main if c.regime.name not in TUNE_CELLS]
    tuned = [c for c in main if c.regime.name in TUNE_CELLS]
    shown = main + sanity  # a run of the sanity cell alone still gets its tables (no acceptance count)
    if shown:
        heat_map(shown, budgets, png, f"Regime benchmark, seeds {list(seeds)}")
    seeds_held_out = not set(seeds) & set(TUNE_SEEDS)
    lines = [
        "# Regime benchmark: does curation make the policy better than BC?",
        "",
        f"Command: `{command}`  ",
        f"Machine: {describe_machine()}  ",
        f"Date: {time.strftime('%Y-%m-%d')}; wall time {wall / 60:.1f} min "
        f"(grid {grid_seconds / 60:.1f} min).",
        "",
        "Kinematic wiping in R^d (`recipes/regimes/simulator.py`): state = end-effector position, action = "
        "commanded velocity, x_{t+1} = x_t + a_t / 20 Hz; reference = 90% of a 0.15 m circle (plus a 4 cm "
        "sinusoid per extra dimension), ~8 s per demo with per-demo pace (duration and smooth time warp); "
        "the operator commands v_ref(t) + gain (p_ref(t) - x_t) + noise and short slips add a constant "
        "biased velocity. Each cell changes one factor of the base cell (10 demos, 2-D, 2 slips of 12 "
        "frames at 0.15 m/s in random directions per demo, gain 2/s, warp 0.5, noise 4 mm/s). Policies: the "
        "project's 2x128 ReLU MLP with the `pacer` policy's loss (mean over the batch of w Huber(f(x) - y), "
        "state and labels normalised with the state / executed-action statistics), Adam 1e-3, clip 1, batch "
        "512; all rows and seeds of a cell are trained as one batched network "
        "(`recipes/regimes/trainer.py`), and the "
        f"same run is evaluated after {' and '.join(map(str, budgets))} optimiser steps. Evaluation: "
        f"{'2' if quick else '4'} closed-loop rollouts per model from the path start (+3 mm noise), confined "
        f"to the path's bounding box + {WORKSPACE_MARGIN} m, until the arc is swept (or 320 steps); RMSE and "
        "MaxDev are distances to the reference path. Every curated row uses the normalised-time phase "
        "(the benchmark measures trust and repair, not the phase estimator).",
        "",
        "Ratios are (mean over seeds of the row's RMSE) / (mean over seeds of BC's RMSE) in the same cell; "
        "below 1 is better than BC. Bold: best non-BC row of the cell.",
        "",
        f"**Held out.** The default was chosen on the cells {', '.join(repr(c) for c in TUNE_CELLS)} with "
        f"seeds {list(TUNE_SEEDS)}. This run uses seeds {list(seeds)}"
        + (" (none of them used for tuning)" if seeds_held_out else " (TUNING SEEDS: not a held-out result)")
        + "; the acceptance numbers are given separately for the cells not used for tuning.",
        "",
        "## Rows",
        "",
        *rows_lines(rows),
        "",
        "## Summary",
        "",
    ]
    if main:
        lines += acceptance_lines(held_out, budgets, "held-out cells")
        lines += acceptance_lines(main, budgets, "all cells (the tuning cells with new seeds included)")
        lines += summary_lines(main, budgets, "all cells") + [""]
        if held_out:
            lines += summary_lines(held_out, budgets, "held-out cells") + [""]
        if tuned:
            lines += summary_lines(tuned, budgets, "tuning cells, new seeds") + [""]
    elif sanity:
        lines += ["Only the slip-free sanity cell ran: nothing to gain over BC, no acceptance count.", ""]
    if shown:
        lines += [f"![ratio to BC]({png.name})", ""]
        for b in budgets:
            lines += [f"## RMSE / BC, {b} steps", "", *ratio_table(shown, b), ""]
        for b in budgets:
            lines += [f"## MaxDev / BC, {b} steps", "", *ratio_table(shown, b, "max_dev"), ""]
        lines += [
            "## Seed agreement",
            "",
            "On how many seeds a row's rollout RMSE is below BC's (paired seeds: the same dataset, initial "
            "weights, minibatches and rollout starts). Where even the clean-command oracle does not beat BC "
            "on every seed, the cell's ratio is within the seed-to-seed spread of the closed loop.",
            "",
            *agreement_lines(main or sanity, budgets),
            "",
        ]
    if main:
        lines += [
            "## Labels and trust (mean over cells and seeds)",
            "AUROC of 1 - w against the planted slip frames; precision / recall of w < 0.5; `clean w<0.5`: "
            "fraction of slip-free frames down-weighted; label error: mean ||y - clean command|| on "
            "slip-free and on slip frames; gain retention: the labels' corrective gain (regression of the "
            "label's component across the path on the cross-path state error, slip-free frames) over the "
            "operator's.",
            "",
            *quality_lines(main),
            "",
        ]
    if sanity:
        lines += ["Slip-free sanity cell (not in the acceptance count):", "", *quality_lines(sanity), ""]
    lines += checks_lines(checks)
    if notes:
        lines += [notes, ""]
    text = "\n".join(lines)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)


def _isnan(x: float) -> bool:
    return isinstance(x, float) and math.isnan(x)
