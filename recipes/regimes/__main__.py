"""``python -m recipes.regimes``: the regime benchmark (curation that makes policies better, or not).

For each cell of a grid of demonstration regimes (slip magnitude, length, direction, slips per demo,
operator gain, number of demos, pace variation, dimension, fraction of demos with slips), for each seed,
every row's labels are curated, all (row, seed) policies of the cell are trained as one batched MLP, and
each is rolled out closed loop after 250 and 2,000 optimiser steps of the same run. Writes the report
(``--out``, default docs/results/regimes.md), its heat map next to it, and the raw numbers as JSON.

``--quick`` runs a tiny version (2 cells, 1 seed, 60 steps, quick checks) in about a minute.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from pathlib import Path

from pacer_curate.config import CurationConfig

from .checks import run_checks
from .grid import (
    BUDGETS,
    CELLS,
    CONSENSUS_REPAIR,
    DETREND_BEFORE,
    NEW,
    REPORT_SEEDS,
    ROW_SETS,
    SANITY_CELLS,
    TIME_PHASE,
    TUNE_CELLS,
    TUNE_SEEDS,
    CellResult,
    run_cell,
)
from .write import write_report

NOTES = Path(__file__).with_name("notes.md")
"""Hand-written interpretation appended to the report (what the numbers mean, what fails and why)."""


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m recipes.regimes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--quick", action="store_true", help="tiny grid for tests (about a minute)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help=f"default {list(REPORT_SEEDS)}")
    p.add_argument(
        "--tune", action="store_true", help=f"the tuning run: seeds {list(TUNE_SEEDS)}, tuning cells"
    )
    p.add_argument("--cells", nargs="+", default=None, help="subset of cells by name")
    p.add_argument(
        "--rows", choices=sorted(ROW_SETS), default="report", help="set of rows (methods); default report"
    )
    p.add_argument("--jobs", type=int, default=2, help="(cell, seed) units run at the same time (processes)")
    p.add_argument("--out", type=Path, default=None, help="report (default docs/results/regimes.md)")
    p.add_argument(
        "--json", type=Path, default=None, help="raw results (default outputs/regimes/<name>.json)"
    )
    p.add_argument("--cache", type=Path, default=Path("outputs/regimes/cache"), help="curated-label cache")
    p.add_argument("--no-checks", action="store_true", help="skip the acceptance checks")
    p.add_argument(
        "--render-only",
        action="store_true",
        help="rewrite the report from the raw JSON of an earlier run (its command, wall time and seeds)",
    )
    return p.parse_args(argv)


REPORT = Path("docs/results/regimes.md")


def _notes(quick: bool, rows: str, out: Path) -> str:
    """The hand-written notes of a full run written to its default page: notes.md for the report,
    notes_<rows>.md for a row set that has one (they discuss those rows and numbers)."""
    suffix = "" if rows == "report" else "_" + rows.replace("-", "_")
    if quick or out != REPORT.with_name(f"regimes{suffix}.md"):
        return ""
    notes = NOTES.with_name(f"notes{suffix}.md")
    return notes.read_text() if notes.exists() else ""


def _seed_job(args: tuple) -> CellResult:
    regime, rows, seed, kw = args
    return run_cell(regime, rows, (seed,), **kw)


def run_grid(cells: list, rows: tuple, seeds: tuple[int, ...], jobs: int, kw: dict) -> list[dict]:
    """Every cell on every seed; the work units are (cell, seed), so that two processes stay busy to the
    end (a model depends on its own seed only: :meth:`CellResult.merge`)."""
    from tqdm import tqdm

    units = [(c, rows, s, kw) for c in cells for s in seeds]
    parallel = jobs > 1 and len(units) > 1
    with ProcessPoolExecutor(jobs) if parallel else nullcontext() as ex:
        done = ex.map(_seed_job, units) if ex is not None else map(_seed_job, units)  # in unit order
        bar = tqdm(done, total=len(units), desc="regime grid (cell, seed)", unit="unit", file=sys.stderr)
        parts = list(bar)
    n = len(seeds)
    return [CellResult.merge(parts[i : i + n]).to_json() for i in range(0, len(parts), n)]


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    started = time.time()
    cells = list(CELLS) + list(SANITY_CELLS)
    if args.tune:
        cells = [c for c in cells if c.name in TUNE_CELLS]
    if args.cells:
        unknown = set(args.cells) - {c.name for c in cells}
        if unknown:
            raise SystemExit(f"unknown cells {sorted(unknown)}; known: {[c.name for c in cells]}")
        cells = [c for c in cells if c.name in args.cells]
    seeds = tuple(args.seeds or (TUNE_SEEDS if args.tune else REPORT_SEEDS))
    kw: dict = {"cache_dir": args.cache}
    budgets = BUDGETS
    if args.quick:
        cells = [c for c in cells if c.name in ("base", "7-D")]
        seeds = seeds[:1]
        budgets = (20, 60)
        kw.update(budgets=budgets, n_rollouts=2, horizon=200, batch=256)
    name = "regimes_quick" if args.quick else ("regimes_tune" if args.tune else "regimes")
    if args.rows != "report":
        name += "_" + args.rows.replace("-", "_")
    out = args.out or Path("docs/results") / f"{name}.md"
    raw = args.json or Path("outputs/regimes") / f"{name}.json"
    if args.render_only:
        saved = json.loads(raw.read_text())
        meta = saved["meta"]
        write_report(
            [CellResult.from_json(r) for r in saved["cells"]],
            saved["checks"],
            out,
            rows=ROW_SETS[meta.get("rows", "report")],
            budgets=tuple(meta["budgets"]),
            seeds=tuple(meta["seeds"]),
            command=meta["command"],
            wall=meta["wall"],
            grid_seconds=meta["grid_seconds"],
            quick=meta["quick"],
            notes=_notes(meta["quick"], meta.get("rows", "report"), out),
        )
        print(f"wrote {out} from {raw}")
        return 0
    rows = ROW_SETS[args.rows]
    t0 = time.time()
    results = run_grid(cells, rows, seeds, args.jobs, kw)
    grid_seconds = time.time() - t0
    checks = {}
    if not args.no_checks:
        t1 = time.time()
        configs = {
            "PACER (recovery)": CurationConfig.from_preset(NEW, phase=TIME_PHASE),
            "PACER (paper)": CurationConfig.from_preset("paper", phase=TIME_PHASE),
            # the default from 2026-12-17's fourth change to 2026-12-24: its repair, against the consensus
            # alone, moves clean real-like labels toward the other demos (docs/method.md)
            "recovery, repair against the consensus": CurationConfig.from_preset(
                NEW, phase=TIME_PHASE, **dict(CONSENSUS_REPAIR)
            ),
            # the default before 2026-12-17's fourth change (the repair detrended over the trust's 41 frames)
            "recovery, repair detrended": CurationConfig.from_preset(
                NEW, phase=TIME_PHASE, **dict(DETREND_BEFORE)
            ),
            # position targets compared as recorded, as before --action-frame (2026-12-23): on the teleop
            # recording the default compares a - x (docs/method.md)
            "recovery, actions as recorded": CurationConfig.from_preset(
                NEW, phase=TIME_PHASE, action_frame="absolute"
            ),
        }
        if args.rows != "report":  # a tuning set: is each variant still calibrated on clean data?
            configs.update(
                {r.name: r.config() for r in rows if r.kind in ("pacer", "curated") and r.name not in configs}
            )
        checks = run_checks(configs, quick=args.quick)
        checks["seconds"] = time.time() - t1
    command = "python -m recipes.regimes " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    meta = {
        "command": command.strip(),
        "wall": time.time() - started,
        "grid_seconds": grid_seconds,
        "seeds": list(seeds),
        "budgets": list(budgets),
        "quick": args.quick,
        "rows": args.rows,
    }
    raw.parent.mkdir(parents=True, exist_ok=True)
    raw.write_text(json.dumps({"cells": results, "checks": checks, "meta": meta}, indent=1))
    write_report(
        [CellResult.from_json(r) for r in results],
        checks,
        out,
        rows=rows,
        budgets=budgets,
        seeds=seeds,
        command=meta["command"],
        wall=meta["wall"],
        grid_seconds=grid_seconds,
        quick=args.quick,
        notes=_notes(args.quick, args.rows, out),
    )
    print(f"wrote {out} ({time.time() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
