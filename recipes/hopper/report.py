"""Table 1 statistics, the claim check, the figure and the results document of the Hopper experiment."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
from scipy import stats

from .experiment import BASELINES, PACER_ROWS

LABELS = {
    "pacer_bc": "BC",
    "pacer_wbc": "Weighted-BC",
    "pacer_bcrnn": "BC-RNN",
    "pacer_ileed": "ILEED",
    "pacer": "PACER (paper)",
    "pacer_default": "PACER (default)",
    "pacer_paper_cyclic": "PACER (paper), cyclic phase",
}
PAPER_ARGS = ("--preset", "paper")
"""The "pacer" row's curation unless ``--curate-args`` says otherwise (``experiment.Plan.curate_args``)."""


def row_labels(curate_args: tuple[str, ...] | list[str] = PAPER_ARGS) -> dict[str, str]:
    """The row names of a run: the "pacer" row is "PACER (paper)" only when it curated with the paper's
    preset; with other ``--curate-args`` it is named by them ("PACER (`pacer-curate --repair-detrend`)")."""
    labels = dict(LABELS)
    if tuple(curate_args) != PAPER_ARGS:
        labels["pacer"] = f"PACER (`{shlex.join(['pacer-curate', *curate_args])}`)"
    return labels


ROWS_NOTE = (
    "Rows: *PACER (paper)* is the paper's math (`pacer-curate --preset paper`: its learned state-only "
    "phase, z = r / MAD, labels pulled to the action-only per-bin median); *PACER (default)* is this "
    "project's default curation (plain `pacer-curate`: the state-conditioned, pooled, calibrated consensus "
    "of docs/method.md, with `--phase-method auto`, which picks the cyclic phase here, docs/phase.md); "
    "*PACER (paper), cyclic phase* is the paper's math on the cyclic phase (`--preset paper --phase-method "
    "cyclic`), to separate the phase from the consensus. Every PACER row trains the same "
    "`--policy.type=pacer` with the same budget; the baselines train on the raw `action` (Weighted-BC "
    "weights demos by the ground-truth corruption)."
)
HAND_WRITTEN = "<!-- hand-written discussion below: kept when the results are regenerated -->"


def seed_summary(per_seed: dict) -> dict:
    """Mean +- std and 95% CI half-width (Student t) across per-seed mean returns (paper Table 1)."""
    means = np.array([np.mean(r) for _, r in sorted(per_seed.items())], dtype=np.float64)
    n = len(means)
    std = float(np.std(means, ddof=1)) if n > 1 else float("nan")
    ci = float(stats.t.ppf(0.975, n - 1) * std / np.sqrt(n)) if n > 1 else float("nan")
    episodes = np.concatenate([np.asarray(r, dtype=np.float64) for r in per_seed.values()])
    return {
        "mean": float(means.mean()),
        "std": std,
        "ci95": ci,
        "n_seeds": n,
        "n_episodes": int(episodes.size),
        "seed_means": means.tolist(),
        "episode_std": float(episodes.std(ddof=1)) if episodes.size > 1 else float("nan"),
    }


def summarise_returns(returns: dict) -> dict:
    """{method: {setting: seed_summary}} from {method: {setting: {seed: [returns]}}}."""
    return {
        m: {s: seed_summary(per_seed) for s, per_seed in by_setting.items()}
        for m, by_setting in returns.items()
    }


def claim_check(table: dict, method: str = "pacer", threshold: float = 0.5) -> dict:
    """Relative gain of a PACER row's mean return over the best baseline, per setting (paper: > 50%).

    The baselines are the non-PACER rows of `table` (`BASELINES`): PACER rows never compete with each other.
    """
    out = {}
    for setting in ("clean", "perturbed"):
        baselines = {m: v[setting]["mean"] for m, v in table.items() if m in BASELINES and setting in v}
        if method not in table or not baselines:
            continue
        best = max(baselines, key=baselines.__getitem__)
        gain = table[method][setting]["mean"] / baselines[best] - 1.0 if baselines[best] > 0 else float("nan")
        out[setting] = {
            "best_baseline": best,
            "baseline_mean": baselines[best],
            "gain": gain,
            "holds": gain > threshold,
        }
    return out


def fmt(x: float | None, digits: int = 1) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def markdown_table(table: dict, labels: dict[str, str] = LABELS) -> str:
    rows = [
        "| Method | Clean return ↑ | Perturbed return ↑ |",
        "|---|---|---|",
    ]
    for method, by_setting in table.items():
        cells = []
        for setting in ("clean", "perturbed"):
            s = by_setting.get(setting)
            cells.append("—" if s is None else f"{fmt(s['mean'])} ± {fmt(s['std'])} [{fmt(s['ci95'])}]")
        rows.append(f"| {labels.get(method, method)} | {cells[0]} | {cells[1]} |")
    return "\n".join(rows)


def plot_returns(returns: dict, table: dict, path: Path, labels: dict[str, str] = LABELS) -> None:
    """Bar chart: mean return per method and setting, error bars = std across seeds, dots = per-seed means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(table)
    x = np.arange(len(methods))
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=120)
    for k, (setting, colour) in enumerate((("clean", "#4C72B0"), ("perturbed", "#DD8452"))):
        means = [table[m][setting]["mean"] for m in methods]
        stds = [np.nan_to_num(table[m][setting]["std"]) for m in methods]
        pos = x + (k - 0.5) * 0.38
        ax.bar(pos, means, width=0.36, yerr=stds, capsize=3, color=colour, label=setting, alpha=0.85)
        for p, m in zip(pos, methods, strict=True):
            seed_means = table[m][setting]["seed_means"]
            ax.scatter(np.full(len(seed_means), p), seed_means, s=10, color="black", zorder=3)
    ax.set_xticks(x, [labels.get(m, m) for m in methods])
    ax.set_ylabel("episodic return")
    ax.set_title("Hopper-v4: return per method (bars: mean over seeds, dots: per-seed means)", fontsize=9)
    ax.legend(frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min"


def render_doc(
    result: dict, table: dict, claim: dict, figure: Path, doc: Path, command: str, labels: dict[str, str]
) -> str:
    plan, demos, det, budget = result["plan"], result["demos"], result["detection"], result["budget"]
    expert = result.get("expert")
    figure_ref = figure.relative_to(doc.parent) if figure.is_relative_to(doc.parent) else figure
    lines = [
        "# Hopper-v4: reproducing the paper's Table 1",
        "",
        f"Generated by `{command}` on {result['machine']}. Total wall time "
        f"{_minutes(result['timings']['total'])}"
        " (stages cached under the work directory are not re-run and not counted).",
        "",
        "## Result",
        "",
        markdown_table(table, labels),
        "",
        f"Mean ± std across {plan['seeds'].__len__()} training seeds' mean returns, 95% CI half-width "
        f"(Student t) in brackets; each seed is evaluated on {plan['episodes']} episodes per setting "
        f"(reset seeds 100000 + 1000·seed + k, the same for every method).",
        "",
        f"![returns per method]({figure_ref})",
        "",
        "### The paper's claim",
        "",
        "PACER improves mean return by > 50% over the best baseline in the clean setting, with a similar "
        "gain under perturbation (paper Sec. 4: 1671.9 → 2545.1 clean).",
        "",
    ]
    for method in (m for m in table if m in PACER_ROWS):
        for setting, c in claim_check(table, method=method).items():
            verdict = "**holds**" if c["holds"] else "**does not hold**"
            lines.append(
                f"- {setting}: {labels[method]} {fmt(table[method][setting]['mean'])} vs best baseline "
                f"{labels.get(c['best_baseline'], c['best_baseline'])} {fmt(c['baseline_mean'])}: "
                f"gain {100 * c['gain']:+.1f}% → {verdict} here."
            )
    lines += [
        "",
        ROWS_NOTE,
        "",
        "### Detection quality of PACER's trust weights, and the phase each curation used",
        "",
        "Against `ground_truth.corrupted` (1 on perturbed frames), frames flagged when `pacer.weight` < 0.5; "
        "the phase from each run's `meta/pacer/curation.json` (`phase_quality`: method, verdict, median "
        "per-episode Kendall tau against the frame index).",
        "",
        detection_table(result.get("pacer_rows", {"pacer": det}), labels),
        "",
        "## Setup",
        "",
        f"- Expert: {expert_line(expert)}",
        f"- Demonstrations: {demos['n_demos']} perturbed expert rollouts, {demos['n_frames']} frames; "
        f"lengths "
        f"{demos['lengths']}; returns {demos['returns']}; {demos['n_terminated_early']} terminated early "
        f"(fell) "
        f"and are kept; {100 * demos['corrupted_fraction']:.1f}% of frames perturbed.",
        "- Demo perturbations (`recipes/hopper/demos.py: DEMO_PERTURBATION`): segments start with hazard "
        "5/1000 "
        "per step, last 10–25 steps (0.08–0.2 s), add a constant offset of magnitude U(0.5, 1.0) and random "
        "sign to 1–2 random joints, clipped to [-1, 1]. The executed (perturbed) actions are recorded.",
        "- Test-time perturbed setting (`--env.setting=perturbed`): the same segment process applied to the "
        "policy's actions with hazard 4/1000, 10–25 steps, offsets U(0.5, 1.0) on 1–2 joints, seeded per "
        "episode from the reset seed (identical perturbation schedule for every method).",
        f"- Training: `lerobot-train`, every method with the same budget of "
        f"{fmt(plan['epochs'], 1) if plan['steps'] is None else 'fixed steps, not'} epochs "
        "(paper: 240 epochs), "
        f"seeds {list(plan['seeds'])}: "
        + "; ".join(
            f"{labels.get(m, m)} {b['steps']} steps × batch {b['batch_size']}" for m, b in budget.items()
        )
        + f" (BC-RNN: windows of 32 frames, an epoch = frames / {plan['rnn_stride']} windows as in the "
        "paper's stride 16; the others: an epoch = all frames; the policy plugin's batch 256 instead of the "
        "paper's 8192, see `docs/policies.md`).",
        f"- Evaluation: {eval_line(plan['eval_backend'])}",
        "",
        "## Wall time per stage",
        "",
        "| stage | wall |",
        "|---|---|",
        *[f"| {k} | {_minutes(v)} |" for k, v in result["timings"].items()],
        "",
        *(
            [f"With `--jobs {plan['jobs']}` trainings overlap: a train row adds up its runs' wall times.", ""]
            if plan.get("jobs", 1) > 1
            else []
        ),
        "## Commands",
        "",
        "```bash",
        command,
        "# which ran (one line per call):",
        *result["commands"],
        "```",
        "",
        "Raw per-episode returns: `results.json` in the work directory.",
        "",
    ]
    return "\n".join(lines)


def detection_table(rows: dict, labels: dict[str, str] = LABELS) -> str:
    """One line per PACER row: detection metrics at w < 0.5 and the phase its curation used."""
    keys = ("auroc", "precision", "recall", "flagged_fraction", "corrupted_fraction")
    lines = [
        "| PACER row | AUROC | precision | recall | flagged | corrupted | phase (verdict, median tau) |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, det in rows.items():
        phase = det.get("phase") or {}
        shown = f"{phase.get('method')} ({phase.get('verdict')}, {fmt(phase.get('kendall_tau_median'), 2)})"
        cells = " | ".join(fmt(det.get(k, float("nan")), 3) for k in keys)
        lines.append(f"| {labels.get(method, method)} | {cells} | {shown if phase else 'n/a'} |")
    return "\n".join(lines)


def expert_line(expert: dict | None) -> str:
    if expert is None:
        return "none (random actions stand in: smoke run)"
    return (
        f"{expert['algo'].upper()} ({expert['steps']} env steps, seed {expert['seed']}), "
        f"mean return {expert['mean_return']:.1f} ± {expert['std_return']:.1f} over "
        f"{expert['eval_episodes']} "
        f"episodes; trained with `{expert['command']}` (`recipes/hopper/expert/expert.json`)."
    )


def eval_line(backend: str) -> str:
    if backend == "lerobot-eval":
        return "`lerobot-eval --env.type=pacer_hopper --env.setting={clean,perturbed}` per checkpoint."
    return (
        "in-process with lerobot-eval's own rollout code (`lerobot.scripts.lerobot_eval.eval_policy`) on the "
        "`pacer_hopper` env plugin, policy/processors built as `lerobot-eval` builds them, no video "
        "rendering "
        "(one process for all checkpoints: `lerobot-eval`'s start-up and 10 rendered episodes per call cost "
        "more than the rollouts on this CPU). Equivalent call: `lerobot-eval --policy.path=CKPT "
        "--env.type=pacer_hopper --env.setting=perturbed --eval.n_episodes=10 --seed=100000`."
    )


def write_report(result: dict, work: Path, doc: Path, figure: Path, command: str) -> dict:
    """Write results.json (work), the figure and the doc (keeping its hand-written part); return the table."""
    table = summarise_returns(result["returns"])
    claim = claim_check(table)
    (work / "results.json").write_text(
        json.dumps({**result, "table": table, "claim": claim}, indent=2) + "\n"
    )
    labels = row_labels(result["plan"].get("curate_args", PAPER_ARGS))
    plot_returns(result["returns"], table, figure, labels)
    text = render_doc(result, table, claim, figure, doc, command, labels)
    kept = ""
    if doc.exists() and HAND_WRITTEN in doc.read_text():
        kept = doc.read_text().split(HAND_WRITTEN, 1)[1]
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text + "\n" + HAND_WRITTEN + (kept or "\n"))
    return {"table": table, "claim": claim}
