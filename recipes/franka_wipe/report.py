"""Write ``docs/results/franka_wipe.md`` from the experiment's results (numbers as the run printed them)."""

from __future__ import annotations

import time
from pathlib import Path

from recipes.machine import describe_machine

PACER_ROW = "PACER (paper)"
"""The row the paper's claim is checked on (its math: ``pacer-curate --preset paper``)."""
DEFAULT_ROW = "PACER (default)"
"""The project's default curation (plain ``pacer-curate IN OUT``; not in the paper)."""
ROWS_TEXT = (
    "Rows: *PACER (paper)* is the paper's math (`pacer-curate --preset paper`: Sec. 3.2-3.5 with Table 3's "
    "constants, the learned state-only phase); *PACER (default)* is this project's default curation (plain "
    "`pacer-curate IN OUT`, not in the paper: a state-conditioned anchor, temporally pooled and calibrated "
    "consensus and `--phase-method auto`, see docs/method.md). Both train `--policy.type=pacer` with its "
    "defaults, which weight the loss by `pacer.weight` on the paper curation and use unit weights on the "
    "default's repaired labels (docs/policies.md). The baselines train on the raw `action` of the same "
    "dataset."
)
PAPER = {  # Table 2 of the paper: (RMSE mean, std, CI), (MaxDev mean, std, CI)
    "BC": ((0.1733, 0.0166, 0.0188), (0.3239, 0.0297, 0.0336)),
    "BC-RNN": ((0.2445, 0.0265, 0.0300), (0.4791, 0.0484, 0.0548)),
    "Weighted-BC": ((0.1492, 0.0273, 0.0309), (0.2804, 0.0337, 0.0381)),
    "ILEED": ((0.1909, 0.0180, 0.0204), (0.3590, 0.0492, 0.0557)),
    "PACER (paper)": ((0.0818, 0.0180, 0.0204), (0.1356, 0.0264, 0.0299)),
}


def _fmt(stat: dict, digits: int = 4) -> str:
    if stat["std"] != stat["std"]:  # NaN: one seed
        return f"{stat['mean']:.{digits}f} (1 seed)"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f} [{stat['ci95']:.{digits}f}]"


def _table(names: list[str], summary: dict) -> list[str]:
    lines = [
        "| Method | RMSE (m) ↓ | MaxDev (m) ↓ | progress | arc completed | seeds |",
        "|---|---|---|---|---|---|",
    ]
    for name in names:
        if name not in summary:
            lines.append(f"| {name} | not run | | | | 0 |")
            continue
        s = summary[name]
        lines.append(
            f"| {name} | {_fmt(s['rmse'])} | {_fmt(s['max_dev'])} | {s['progress']['mean']:.3f} | "
            f"{100 * s['is_success']['mean']:.0f}% | {s['n_seeds']} |"
        )
    return lines


def claim_check(summary: dict, methods: list[str]) -> list[str]:
    baselines = [m for m in methods if not m.startswith("PACER") and m in summary]
    if PACER_ROW not in summary or not baselines:
        return [f"{PACER_ROW} or the baselines did not run; no comparison."]
    best = min(baselines, key=lambda m: summary[m]["rmse"]["mean"])
    best_max = min(baselines, key=lambda m: summary[m]["max_dev"]["mean"])
    p = summary[PACER_ROW]
    rmse_red = 1 - p["rmse"]["mean"] / summary[best]["rmse"]["mean"]
    max_ratio = summary[best_max]["max_dev"]["mean"] / p["max_dev"]["mean"]
    change = f"{100 * abs(rmse_red):.0f}% {'lower' if rmse_red >= 0 else 'higher'}"
    lines = [
        f"- Best baseline by RMSE: **{best}** ({summary[best]['rmse']['mean']:.4f} m). {PACER_ROW}: "
        f"{p['rmse']['mean']:.4f} m, i.e. **{change}** RMSE than the best baseline (paper: 45% lower, "
        "Weighted-BC 0.1492 -> PACER 0.0818).",
        f"- Best baseline by MaxDev: **{best_max}** ({summary[best_max]['max_dev']['mean']:.4f} m). "
        f"{PACER_ROW}: "
        f"{p['max_dev']['mean']:.4f} m, a factor **{max_ratio:.2f}** (paper: 2.07, 0.2804 -> 0.1356).",
        f"- Claim reproduced (>= 40% lower RMSE and > 2x lower MaxDev than the best baseline): "
        f"**{'yes' if rmse_red >= 0.40 and max_ratio > 2 else 'no'}**.",
    ]
    if DEFAULT_ROW in summary:
        d = summary[DEFAULT_ROW]
        red = 1 - d["rmse"]["mean"] / summary[best]["rmse"]["mean"]
        ratio = summary[best_max]["max_dev"]["mean"] / d["max_dev"]["mean"]
        lines.append(
            f"- {DEFAULT_ROW}: RMSE {d['rmse']['mean']:.4f} m ({100 * abs(red):.0f}% "
            f"{'lower' if red >= 0 else 'higher'} than {best}), MaxDev {d['max_dev']['mean']:.4f} m "
            f"(a factor {ratio:.2f} vs {best_max})."
        )
    return lines


def _taus(q: dict) -> str:
    taus = sorted(q["kendall_tau"])
    return f"{taus[0]:.3f} / {taus[len(taus) // 2]:.3f}"


def _phase(q: dict) -> str:
    ph = q.get("phase") or {}
    method = ph.get("method") or "?"
    if ph.get("normalise") and method == "learned":
        method += f" ({ph['normalise']})"
    return f"{method} (`--phase-method {ph.get('requested') or '?'}`)"


def _skipped(flag: str) -> list[str]:
    return [f"Not run in this invocation ({flag}).", ""]


def full_circle_section(result: dict) -> list[str]:
    """The section on the full-circle demonstrations (start = end, the paper's Fig. 1)."""
    names, summary = result.get("full_circle", []), result["summary"]
    quality = result.get("quality_full_circle", {})
    lines = [
        "## Full-circle demonstrations",
        "",
        "The same demo generator, perturbations and seeds, but every demonstration sweeps the whole circle "
        "(`arc_fraction = 1`: it starts and ends at the same point, as in the paper's Fig. 1); rollouts run "
        "in the full-circle env (`WipeEnv(arc_fraction=1.0)`, `lerobot-eval --env.type=pacer_wipe "
        "--env.arc_fraction=1.0`), so progress, *arc completed* and the episode end refer to the full loop. "
        "Training and evaluation are exactly those of the open-arc rows.",
        "",
    ]
    if not result.get("full_circle_seeds"):
        return lines + _skipped("`--no-full-circle` or empty `--full-circle-seeds`")
    lines += [*_table(names, summary), ""] if names else []
    if quality:
        lines += [
            "Phase chosen by each curation (`meta/pacer/curation.json`, `phase_quality`) and Kendall tau of "
            "`pacer.phase` against the frame index per demonstration (min / median), with the detection of "
            "the perturbed frames (w < 0.5):",
            "",
            "| Curation | phase used | verdict | why | tau min / median | AUROC | precision | recall |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for key, q in quality.items():
            ph = q.get("phase") or {}
            why = (ph.get("reason") or "").replace("|", "/")
            lines.append(
                f"| {key} | {_phase(q)} | {ph.get('verdict')} | {why} | {_taus(q)} | {q['auroc']:.3f} | "
                f"{q['precision']:.3f} | {q['recall']:.3f} |"
            )
        lines.append("")
    lines += [*full_circle_findings(result), ""]
    lines += ["Curation commands:", ""]
    lines += [f"- `{c}`" for c in result.get("curate_commands_full_circle", {}).values()]
    return lines + [""]


def full_circle_findings(result: dict) -> list[str]:
    """Two or three sentences on what the full circle changed, from this run's numbers."""
    summary, quality = result["summary"], result.get("quality_full_circle", {})
    out = []
    qd, qp = quality.get("default"), quality.get("paper")
    if qd and qp:
        pd, pp = qd.get("phase") or {}, qp.get("phase") or {}
        chose = pd.get("method")
        how = "kept the" if chose == "learned" else "rejected the learned phase and used the"
        text = (
            f"With start = end, the default curation's `--phase-method auto` {how} **{chose}** phase "
            f"(tau min / median {_taus(qd)}), while `--preset paper` keeps the paper's learned state-only "
            f"phase (verdict *{pp.get('verdict')}*, tau {_taus(qp)})"
        )
        if pp.get("verdict") != "ok":
            text += (
                ": one state-only score cannot give the shared start/end state both ends of the phase, so "
                "the last frames of every loop are binned with the first ones and judged against the wrong "
                "part of the other demos"
            )
        out.append(text + ".")
    pairs = [
        (name.removesuffix(", full circle"), name)
        for name in result.get("full_circle", [])
        if name in summary and name.removesuffix(", full circle") in summary
    ]
    if pairs:
        parts = [
            f"{open_} {summary[open_]['rmse']['mean']:.4f} -> {summary[full]['rmse']['mean']:.4f} m"
            for open_, full in pairs
        ]
        out.append("RMSE, open arc -> full circle: " + "; ".join(parts) + ".")
    base = "BC, full circle"
    rows = [n for n in (f"{DEFAULT_ROW}, full circle", f"{PACER_ROW}, full circle") if n in summary]
    if base in summary and rows:
        b = summary[base]
        parts = []
        for n in rows:
            red = 1 - summary[n]["rmse"]["mean"] / b["rmse"]["mean"]
            ratio = b["max_dev"]["mean"] / summary[n]["max_dev"]["mean"]
            better = "lower" if red >= 0 else "higher"
            parts.append(
                f"{n.removesuffix(', full circle')} {100 * abs(red):.0f}% {better} RMSE and MaxDev a factor "
                f"{ratio:.2f}"
            )
        out.append("Against BC on the full circle: " + "; ".join(parts) + ".")
    return [" ".join(out)] if out else ["The full-circle rows did not run; no comparison."]


def write_report(result: dict, cfg, command: str, path: Path, notes: str = "") -> str:
    summary, quality = result["summary"], result["quality"]
    abl_run = bool(result.get("ablation_seeds", True))
    d = cfg.demos
    lines = [
        "# Franka wiping in MuJoCo (paper Sec. 4, Table 2, Figs. 1-2)",
        "",
        "Generated by `python -m recipes.franka_wipe`; every number below is the one that run printed.",
        "",
        f"- Command: `{command}`",
        f"- Machine: {describe_machine()}",
        f"- Finished: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; wall time of this invocation "
        f"{result['wall_s'] / 60:.1f} min (stages already on disk are reused while their inputs hold, "
        "see `--out` and `recipes/stages.py`)",
        f"- Demonstrations: {d.n_demos} demos, {d.perturb_rate:g} perturbed segments per demo of "
        f"{d.perturb_length} frames, bias {d.perturb_magnitude:g} m/s ({d.perturb_direction} direction), "
        f"durations {d.duration_range[0]:g}-"
        f"{d.duration_range[1]:g} s at 20 Hz, time warp <= {d.warp:g}, noise {d.noise:g} m/s, seed {d.seed}",
        f"- Training: `lerobot-train`, {cfg.epochs} epochs for every method (Appendix B batch sizes: "
        "8192 for the MLPs, 64 windows of 32 frames for BC-RNN; steps = epochs x batches per epoch)",
        f"- Evaluation: {cfg.n_rollouts} rollouts per (method, seed) from the demonstrations' start "
        f"distribution (env seeds 1000..{999 + cfg.n_rollouts}), at most {cfg.episode_length} steps; "
        "in-process with the same `WipeEnv` that `lerobot-eval --env.type=pacer_wipe` uses",
        "",
        "## Table 2 (this run)",
        "",
        "Mean ± std over seeds of the per-seed mean over rollouts, [95% CI = 1.96 std / sqrt(n), the paper's "
        "convention]. *progress*: fraction of the demonstrated arc swept; *arc completed*: rollouts that "
        "reached the end of the arc within the step limit. Open arc (0.9 of the circle); the full circle is "
        "in its own section below.",
        "",
        ROWS_TEXT,
        "",
        *_table(result["methods"], summary),
        "",
        *claim_check(summary, result["methods"]),
        "",
        "Paper's Table 2 for reference: "
        + "; ".join(f"{m} {r[0]:.4f} / {x[0]:.4f}" for m, (r, x) in PAPER.items())
        + " (RMSE / MaxDev, m).",
        "",
        "## Ablations",
        "",
        "Each on top of the paper's math (`--preset paper`), open arc.",
        "",
        *(_skipped("`--no-ablations` or empty `--ablation-seeds`") if not abl_run else []),
        *([*_table(result["ablations"], summary), ""] if result["ablations"] else []),
        "- *phase = time*: `pacer-curate --preset paper --phase-method time`; *centred z*: `--z-score "
        "centred`; *without leave-one-out*: `--no-leave-one-out` (each demo votes in its own consensus).",
        "- *weights only*: `--policy.type=pacer --policy.use_repaired_targets=false` (w * Huber on the raw "
        "action); *repair only*: `--policy.use_weights=false` (unit weights on the repaired targets). Both "
        "on the `--preset paper` curation: the same targets/weights PACER (paper) uses, one part switched "
        "off.",
        "",
        *full_circle_section(result),
        "## PACER's detection of the perturbed frames",
        "",
        "Open arc. Frames flagged when w < 0.5, against `ground_truth.corrupted`; the phase the curation "
        "used and the Kendall tau of the phase against the frame index, per demonstration.",
        "",
        "| Curation | AUROC | precision | recall | flagged | corrupted | phase | tau min / median "
        "| curate (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, q in quality.items():
        lines.append(
            f"| {key} | {q['auroc']:.3f} | {q['precision']:.3f} | {q['recall']:.3f} | "
            f"{q['flagged_fraction']:.3f} | {q['corrupted_fraction']:.3f} | {_phase(q)} | {_taus(q)} | "
            f"{q['curate_s'] if q['curate_s'] is not None else 'n/a'} |"
        )
    lines += [
        "",
        "Label error (m/s, mean ||label - operator's unperturbed command||) of the raw `action` and of "
        "PACER's target `pacer.action`, on perturbed and on clean frames:",
        "",
        "| Curation | raw, perturbed | target, perturbed | raw, clean | target, clean |",
        "|---|---|---|---|---|",
    ]
    for key, q in quality.items():
        e = q.get("label_error")
        if e:
            lines.append(
                f"| {key} | {e['raw_perturbed']:.4f} | {e['target_perturbed']:.4f} | {e['raw_clean']:.4f} | "
                f"{e['target_clean']:.4f} |"
            )
    lines += ["", "Curation commands (OUT = the work folder, `--out`):", ""]
    lines += [f"- `{c}`" for c in result["curate_commands"].values()]
    lines += ["", "## Training commands (seed 0; other seeds change `--seed`)", ""]
    for name in result["rows"]:
        if name in result["results"]:
            r = result["results"][name][0]
            t = r.get("train_s")
            took = f", {t:.0f} s" if t else ""
            lines.append(f"- {name} ({r['steps']} steps, batch {r['batch']}{took}):")
            exe, _, args = r["command"].partition(" ")  # the program by name, wherever it was installed
            lines.append(f"  `{Path(exe).name} {args}`")
    recorded = [r["train_s"] for res in result["results"].values() for r in res if r.get("train_s")]
    n_runs = sum(len(res) for res in result["results"].values())
    lines += [
        "",
        f"{n_runs} trained models; the {len(recorded)} with a recorded training time took "
        f"{sum(recorded) / 60:.0f} min of lerobot-train in total (several trainings ran at once on the "
        "2 shared cores, so each took longer than it would alone).",
    ]
    lines += [
        "",
        "## Figures",
        "",
        f"![demonstrations]({path.stem}_demos.png)",
        "",
        "Fig. 1: the demonstrations; red = frames whose command carried an injected perturbation.",
        "",
        *(
            [
                f"![full-circle demonstrations]({path.stem}_demos_full_circle.png)",
                "",
                "Fig. 1b: the full-circle demonstrations (same generator and seeds, start = end).",
                "",
            ]
            if result.get("full_circle_seeds")
            else []
        ),
        f"![rollouts]({path.stem}_rollouts.png)",
        "",
        "Fig. 2: rollouts (seed 0) of every row over the reference circle (dashed).",
        "",
    ]
    if notes:
        lines += [notes.strip(), ""]
    text = "\n".join(lines)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return text
