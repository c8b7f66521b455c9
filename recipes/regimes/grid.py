"""The regime grid: cells (how demos are made), rows (how labels are curated), and one cell's run.

A cell is one :class:`~recipes.regimes.simulator.Regime`; the grid varies one factor at a time around the
base cell (the Franka wiping recipe's setting). A row turns a cell's demos into training labels and
per-frame weights. For each cell, every (row, seed) model is trained in one batched run
(:mod:`recipes.regimes.trainer`) and evaluated at both budgets from the same run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pacer_curate.config import CurationConfig, repaired_labels_need_weights
from pacer_curate.metrics import detection_metrics
from pacer_curate.pipeline import curate

from .simulator import (
    FPS,
    Demos,
    Regime,
    corrective_gain,
    dense_reference,
    make_demos,
    path_metrics,
    reference,
)
from .trainer import Job, Policies, train

BUDGETS = (250, 2000)
WORKSPACE_MARGIN = 0.1
"""Rollouts are confined to the path's bounding box plus this margin (m), like a robot at its workspace
limits, so that a policy that runs away counts as a bounded failure instead of an overflow."""
TIME_PHASE = {"method": "time"}
"""Every curated row uses the normalised-time phase: the benchmark measures trust and repair, not the phase
estimator (which another part of the engine chooses), and the learned phase would dominate its run time."""

CELLS: tuple[Regime, ...] = (
    Regime("base"),
    Regime("slip 0.05 m/s", slip_magnitude=0.05),
    Regime("slip 0.30 m/s", slip_magnitude=0.30),
    Regime("slip 4 frames", slip_length=4),
    Regime("slip 30 frames", slip_length=30),
    Regime("fixed direction", slip_direction="fixed"),
    Regime("outward", slip_direction="outward"),
    Regime("1 slip/demo", slips_per_demo=1),
    Regime("4 slips/demo", slips_per_demo=4),
    Regime("gain 0.5/s", gain=0.5),
    Regime("gain 4/s", gain=4.0),
    Regime("4 demos", n_demos=4),
    Regime("30 demos", n_demos=30),
    Regime("no pace var.", pace=0.0),
    Regime("pace 0.9", pace=0.9),
    Regime("7-D", dim=7),
    Regime("14-D", dim=14),
    Regime("30% demos slip", corrupted_fraction=0.3),
)
SANITY_CELLS: tuple[Regime, ...] = (Regime("no slips", corrupted_fraction=0.0),)
"""Cells outside the acceptance count: with no slips there is nothing to gain over BC (do no harm)."""

TUNE_CELLS = (
    "base",
    "slip 0.05 m/s",
    "slip 30 frames",
    "fixed direction",
    "gain 4/s",
    "4 demos",
    "pace 0.9",
    "7-D",
)
"""Cells whose results (on TUNE_SEEDS) chose the default; the others are held out."""
TUNE_SEEDS = (100, 101, 102)
REPORT_SEEDS = (0, 1, 2)


@dataclass(frozen=True)
class Row:
    """One method: ``kind`` says where labels and weights come from; ``config`` the curation options."""

    name: str
    kind: str  # bc | oracle | oracle_frames | pacer | curated | weights_only | repair_only
    preset: str = "default"
    overrides: tuple[tuple[str, Any], ...] = ()
    recorded: str = "velocity"
    """What the curation is given as the action: the simulator's commanded ``velocity`` a, or the position
    ``targets`` x + a / fps an arm under position control is sent (most LeRobot recordings). The labels are
    turned back into velocities, (y* - x) fps, so the policy, its training and its rollouts are the same
    and only the curation differs."""

    def config(self) -> CurationConfig:
        values = dict(self.overrides)
        values["phase"] = {**TIME_PHASE, **dict(values.get("phase", {}))}
        return CurationConfig.from_preset(self.preset, **values)

    @property
    def weighted_loss(self) -> bool:
        """Whether the row's loss weights y* by w: "curated" always, "pacer" as the policy's default does."""
        if self.kind == "pacer":
            return repaired_labels_need_weights(self.config().to_dict())
        return self.kind == "curated"

    def describe(self) -> str:
        if self.kind == "bc":
            return "raw actions, w = 1"
        if self.kind == "oracle":
            return "the operator's clean command on every frame, w = 1"
        if self.kind == "oracle_frames":
            return "raw actions, w = 0 on the planted slip frames and 1 elsewhere"
        opts = ", ".join(f"{k}={v!r}" for k, v in self.overrides)
        weights = "y* and w" if self.weighted_loss else "y*, w = 1"
        how = {
            "pacer": f"{weights} (`--policy.type=pacer`'s default here)",
            "curated": "y* and w",
            "weights_only": "raw actions, w",
            "repair_only": "y*, w = 1",
        }.get(self.kind, f"y*, w + {self.kind.removeprefix('curated_rw')} (1 - w)")
        given = ", curating the position targets x + a / fps" if self.recorded == "targets" else ""
        return (
            f"{how} of `CurationConfig.from_preset({self.preset!r}{', ' if opts else ''}{opts})`, time phase"
            f"{given}"
        )


NEW = "recovery"
"""The preset of the new consensus (pacer_curate/consensus.py; docs/method.md, "The default consensus")."""

PREVIOUS_DEFAULT: tuple[tuple[str, Any], ...] = (("gain_lag", 1), ("repair_tukey_c", 4.685))
"""The values of the options that changed default on 2026-12-17 (second change of that day), as they were."""

DETREND_BEFORE: tuple[tuple[str, Any], ...] = (("repair_detrend", True), ("repair_detrend_window", 0))
"""The repair used the trust's detrended residual until 2026-12-17 (fourth change of that day)."""

CONSENSUS_REPAIR: tuple[tuple[str, Any], ...] = (("repair_detrend", False),)
"""From 2026-12-17 (fourth change) to 2026-12-24 the repair judged and repaired against the consensus alone;
since then it detrends over its own, longer window (``repair_detrend_window`` = 121 frames)."""

ROWS: tuple[Row, ...] = (
    Row("BC", "bc"),
    Row("Weighted-BC", "weights_only", NEW),
    Row("PACER (paper)", "pacer", "paper"),
    Row("PACER (recovery)", "pacer", NEW),
    Row("recovery, repair against the consensus", "pacer", NEW, CONSENSUS_REPAIR),
    Row("recovery, weighted loss", "curated", NEW),
    Row("recovery, phase anchor", "pacer", NEW, (("anchor", "phase"),)),
    Row(
        "recovery, SC of the issue",
        "pacer",
        NEW,
        (("align", "bin"), ("gain_fit", "level"), ("gain_ridge", 0.1)),
    ),
    Row("recovery, no dead zone", "pacer", NEW, (("z_deadzone", 0.0),)),
    Row(
        "recovery, no pooling",
        "pacer",
        NEW,
        (("z_window", 1), ("pace_window", 0), ("detrend_window", 0), ("z_deadzone", 0.0), *CONSENSUS_REPAIR),
    ),
    Row("Oracle (clean command)", "oracle"),
    Row("Oracle (clean frames)", "oracle_frames"),
)
"""The rows of the benchmark. The PACER rows and the ablations train as ``--policy.type=pacer`` does by
default: y* with the weights the curation asks for (:func:`pacer_curate.config.repaired_labels_need_weights`:
w for the paper, unit weights for the default). Weighted-BC uses the recovery preset's trust weights on the
raw actions; "weighted loss" trains the default's y* with w (``--policy.use_weights=true``, the policy's
default before 2026-12-17). Earlier defaults are in :data:`HISTORY` (``--rows history``)."""

HISTORY: tuple[Row, ...] = (
    Row("recovery, repair detrended", "pacer", NEW, DETREND_BEFORE),
    Row("recovery, first differences, repair c 4.685", "pacer", NEW, (*PREVIOUS_DEFAULT, *DETREND_BEFORE)),
    Row("recovery, repair dead zone 2", "curated", NEW, (("repair_deadzone", 2.0), *CONSENSUS_REPAIR)),
)
"""Earlier defaults, as overrides of today's. "repair detrended": the default until 2026-12-17's fourth
change (the repair's strength from the detrended z, and the demo's running median kept in its anchor).
"first differences, repair c 4.685": the default of 2026-12-17's first page (G fitted on first
differences, the repair's strength with the trust's cutoff; it and the next were rows of the report until
the third change of that day, when they left it to keep the grid under 20 minutes). "repair dead zone 2"
gives the default of 2026-12-17 to 12-24 (the repair against the consensus) the trust's dead zone for the
repair, as before 2026-12-16 (and its loss weighted by w, as then). The default of 2026-12-17 to 12-24
itself is a row of the report, "recovery, repair against the consensus"."""


def _variant(name: str, **overrides: Any) -> Row:
    return Row(name, "curated", NEW, tuple(overrides.items()))


def _weighted(row: Row) -> Row:
    """``row`` as it trained before 2026-12-17, when the pacer policy always weighted its loss by w."""
    return dataclasses.replace(row, kind="curated") if row.kind == "pacer" else row


def _as_then(row: Row, then: tuple[tuple[str, Any], ...]) -> Row:
    """``row`` as it ran when the default had the values ``then``; a row's own overrides still win."""
    if row.kind in ("bc", "oracle", "oracle_frames") or row.preset != NEW:
        return row
    own = {k for k, _ in row.overrides}
    extra = tuple((k, v) for k, v in then if k not in own)
    return dataclasses.replace(row, overrides=(*extra, *row.overrides))


def _before_lag(row: Row) -> Row:
    """``row`` with the defaults of before the lagged gain fit and the repair's own cutoff (2026-12-17):
    the tuning sets below ran then."""
    return _as_then(row, (*PREVIOUS_DEFAULT, *DETREND_BEFORE))


def _before_detrend_off(row: Row) -> Row:
    """``row`` with the repair of the default before 2026-12-17's fourth change (``repair_detrend``)."""
    return _as_then(row, DETREND_BEFORE)


def _earlier(row: Row) -> Row:
    """``row`` as it ran before --repair-deadzone existed (the repair strength was the trust w itself)."""
    row = _weighted(row)
    if row.kind in ("bc", "oracle", "oracle_frames"):
        return row
    cfg = row.config()  # the trust's dead zone of the row's own preset and overrides
    if cfg.repair_deadzone == cfg.z_deadzone:
        return row
    return dataclasses.replace(row, overrides=(*row.overrides, ("repair_deadzone", cfg.z_deadzone)))


_BY_NAME = {r.name: r for r in (*ROWS, *HISTORY)}
_REPAIR_ONLY = Row("recovery, repair only", "repair_only", NEW)
_WEIGHTED_NEW = _weighted(_BY_NAME["PACER (recovery)"])
_DEAD_ZONE_15 = _variant("recovery, dead zone 1.5", z_deadzone=1.5)
_TUNING_SETS: dict[str, tuple[Row, ...]] = {
    "dead-zone": tuple(
        _earlier(r)
        for r in (
            *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)", "recovery, no dead zone")),
            _BY_NAME["recovery, no pooling"],
            _DEAD_ZONE_15,
            _variant("recovery, dead zone 1", z_deadzone=1.0),
            _variant("recovery, z window 1", z_window=1),
            _variant("recovery, z window 1, dead zone 1", z_window=1, z_deadzone=1.0),
            _variant("recovery, no pace/detrend", pace_window=0, detrend_window=0),
            _variant("recovery, windows 81", pace_window=81, detrend_window=81),
            _BY_NAME["Oracle (clean command)"],
        )
    ),
    "repair-strength": (
        *(
            _weighted(_BY_NAME[n])
            for n in ("BC", "PACER (paper)", "recovery, repair dead zone 2", "recovery, no dead zone")
        ),
        Row("recovery, repair dead zone 2, repair only", "repair_only", NEW, (("repair_deadzone", 2.0),)),
        _WEIGHTED_NEW,
        _variant("recovery, repair dead zone 1", repair_deadzone=1.0),
        _REPAIR_ONLY,
        Row("recovery, weights lifted 0.5", "curated_rw0.5", NEW),
        _BY_NAME["Oracle (clean command)"],
    ),
    "repair-only-validation": (
        *(_weighted(_BY_NAME[n]) for n in ("BC", "PACER (paper)")),
        _WEIGHTED_NEW,
        _BY_NAME["recovery, repair dead zone 2"],
        _REPAIR_ONLY,
        _BY_NAME["Oracle (clean command)"],
    ),
    "baseline-exclude": (
        *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)")),
        *(
            Row(f"recovery, baseline exclude {z:g}", "pacer", NEW, (("baseline_exclude", z),))
            for z in (3.0, 6.0, 10.0)
        ),
        _BY_NAME["Oracle (clean command)"],
    ),
    "gain-lag": (
        *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)")),
        Row("recovery, gain lag 3", "pacer", NEW, (("gain_lag", 3),)),
        Row("recovery, gain lag 5", "pacer", NEW, (("gain_lag", 5),)),
        Row("recovery, repair c 3", "pacer", NEW, (("repair_tukey_c", 3.0),)),
        Row("recovery, gain lag 3, repair c 3", "pacer", NEW, (("gain_lag", 3), ("repair_tukey_c", 3.0))),
        _BY_NAME["Oracle (clean command)"],
    ),
    "gain-lag-repair-c": (
        *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)")),
        *(
            Row(
                f"recovery, gain lag {lag}, repair c {c:g}",
                "pacer",
                NEW,
                (("gain_lag", lag), ("repair_tukey_c", c)),
            )
            for lag, c in ((3, 3.0), (3, 2.5), (3, 2.0), (5, 3.0), (5, 2.5))
        ),
        _BY_NAME["Oracle (clean command)"],
    ),
    "dead-zone-validation": tuple(
        _earlier(r)
        for r in (
            *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)", "recovery, no dead zone")),
            _DEAD_ZONE_15,
            _BY_NAME["Oracle (clean command)"],
        )
    ),
}
_NO_DETREND = Row("recovery, no detrend", "pacer", NEW, (("detrend_window", 0),))
_DETREND_SETS: dict[str, tuple[Row, ...]] = {
    "few-demos": (
        *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)")),
        Row("recovery, z window 1", "pacer", NEW, (("z_window", 1),)),
        _NO_DETREND,
        Row("recovery, no pace model", "pacer", NEW, (("pace_window", 0),)),
        _BY_NAME["recovery, no pooling"],
        _BY_NAME["Oracle (clean command)"],
    ),
    "detrend-validation": (
        *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)")),
        _NO_DETREND,
        _BY_NAME["Oracle (clean command)"],
    ),
}
_WINDOW_ROWS = {
    w: Row(
        f"recovery, repair detrended {w}",
        "pacer",
        NEW,
        (("repair_detrend", True), ("repair_detrend_window", w)),
    )
    for w in (81, 121)
}
_REPAIR_WINDOW_SETS: dict[str, tuple[Row, ...]] = {
    "repair-window": (
        *(_BY_NAME[n] for n in ("BC", "PACER (recovery)", "recovery, repair detrended")),
        *_WINDOW_ROWS.values(),
        _BY_NAME["Oracle (clean command)"],
    ),
    "repair-window-validation": (
        *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)", "recovery, repair detrended")),
        _WINDOW_ROWS[121],
        _BY_NAME["Oracle (clean command)"],
    ),
}
"""The tuning run and its check on fresh seeds that gave the repair its own detrending window and made it
the default (2026-12-24; ``--tune --rows repair-window --no-checks``, ``--rows repair-window-validation
--seeds 12 13 14 --no-checks``), with the options of their time (:data:`CONSENSUS_REPAIR`): their "PACER
(recovery)" is today's "recovery, repair against the consensus", their "repair detrended 121" today's
default, and "repair detrended" the trust's 41 frames (the default before 2026-12-17's fourth change)."""

TARGET_ROWS: tuple[Row, ...] = (
    *(_BY_NAME[n] for n in ("BC", "PACER (paper)", "PACER (recovery)")),
    Row("PACER (paper), targets", "pacer", "paper", recorded="targets"),
    Row("PACER (recovery), targets", "pacer", NEW, recorded="targets"),
    Row("recovery, targets as recorded", "pacer", NEW, (("action_frame", "absolute"),), recorded="targets"),
    _BY_NAME["Oracle (clean command)"],
)
"""The benchmark's demos recorded as position targets (``--rows targets``, 2026-12-23): the same curations
given x + a / fps instead of a. With ``--action-frame auto`` the default compares (x + a / fps) - x = a / fps,
so "PACER (recovery), targets" should match "PACER (recovery)"; "targets as recorded" is the default
comparing the targets themselves, as it did before ``--action-frame`` existed."""

ROW_SETS: dict[str, tuple[Row, ...]] = {
    "report": ROWS,
    "targets": TARGET_ROWS,
    "history": (
        *(
            _BY_NAME[n]
            for n in ("BC", "PACER (paper)", "PACER (recovery)", "recovery, repair against the consensus")
        ),
        *HISTORY,
        _BY_NAME["Oracle (clean command)"],
    ),
    **{name: tuple(_before_lag(r) for r in rows) for name, rows in _TUNING_SETS.items()},
    **{name: tuple(_before_detrend_off(r) for r in rows) for name, rows in _DETREND_SETS.items()},
    **{
        name: tuple(_as_then(r, CONSENSUS_REPAIR) for r in rows) for name, rows in _REPAIR_WINDOW_SETS.items()
    },
}
"""Named sets of rows (``--rows``): ``report`` is the benchmark, ``history`` today's default beside the
earlier ones (:data:`HISTORY`), ``targets`` the curations given position targets (:data:`TARGET_ROWS`); the
others are tuning runs kept so that the
numbers quoted from them in the notes can be reproduced: ``dead-zone`` on the tuning cells and seeds
(``--tune --rows dead-zone``), ``dead-zone-validation`` its candidate on every cell with seeds that
neither tuning nor the report used (``--rows dead-zone-validation --seeds 3 4 5 --no-checks``), both with
the repair strength of the time (:func:`_earlier`); ``repair-strength`` the tuning run that gave the repair
its own dead zone (``--tune --rows repair-strength --no-checks``), ``repair-only-validation`` the default
against unit weights on its repaired labels with seeds that no other run used
(``--rows repair-only-validation --seeds 6 7 8 --no-checks``); these sets train with the weights of their
time (:func:`_weighted`), so their "PACER (recovery)" is today's "recovery, weighted loss" (before
2026-12-17, the page before this one). ``gain-lag`` and ``gain-lag-repair-c`` are the tuning runs that chose
the lagged fit of G and the repair's own cutoff (``--tune --rows gain-lag --no-checks``, then
``gain-lag-repair-c``). Every tuning set keeps the options of its time (:func:`_before_lag`:
``gain_lag=1``, ``repair_tukey_c=4.685`` and ``repair_detrend=True`` unless the row sets them), so its
"PACER (recovery)" is today's "recovery, first differences, repair c 4.685". ``few-demos`` (``--tune
--rows few-demos --no-checks``, and on '4 demos' alone with seeds 103-122) and ``detrend-validation``
(``--rows detrend-validation --seeds 9 10 11 --no-checks``, seeds that no other run used) are the tuning
run and the check on fresh seeds that took the detrending out of the repair (their "recovery, no detrend"
row has today's labels: the same floats; its weights differ, as the trust still detrends); they keep
``repair_detrend=True`` (:func:`_before_detrend_off`), so their "PACER (recovery)" is today's
"recovery, repair detrended". ``repair-window`` and ``repair-window-validation`` (:data:`_REPAIR_WINDOW_SETS`)
keep the repair against the consensus of their time unless a row sets it."""


def _code_version() -> str:
    root = Path(__file__).resolve().parents[2] / "pacer_curate"
    h = hashlib.sha256()
    for name in ("consensus.py", "trust.py", "repair.py", "pipeline.py", "ribbon.py", "phase.py", "stats.py"):
        path = root / name
        if path.exists():
            h.update(path.read_bytes())
    return h.hexdigest()[:12]


def labels_for(
    row: Row, demos: Demos, cache: dict, cache_dir: Path | None, key: str
) -> dict[str, np.ndarray]:
    """(label, weight) of one row on one dataset; curated rows share a curation per config."""
    n = len(demos.action)
    if row.kind == "bc":
        return {"label": demos.action, "weight": np.ones(n)}
    if row.kind == "oracle":
        return {"label": demos.clean_action, "weight": np.ones(n)}
    if row.kind == "oracle_frames":
        return {"label": demos.action, "weight": (~demos.corrupted).astype(float)}
    cfg = row.config()
    ckey = json.dumps(cfg.to_dict(), sort_keys=True, default=str)
    if row.recorded != "velocity":
        ckey += f"|recorded={row.recorded}"
    if ckey not in cache:
        path = None
        if cache_dir is not None:
            digest = hashlib.sha256(f"{key}|{ckey}|{_code_version()}".encode()).hexdigest()[:20]
            path = cache_dir / f"{digest}.npz"
        if path is not None and path.exists():
            with np.load(path) as f:
                cache[ckey] = {k: f[k] for k in f.files}
        else:
            t0 = time.perf_counter()
            given = demos.action
            if row.recorded == "targets":
                given = demos.state + demos.action / demos.fps
            res = curate(demos.state, given, demos.episode_index, cfg, frame_index=demos.frame_index)
            target = res.target
            if row.recorded == "targets":  # back to the velocity the policy is trained on
                target = (res.target - demos.state) * demos.fps
            cache[ckey] = {
                "target": target,
                "weight": res.weight,
                "seconds": np.array(time.perf_counter() - t0),
            }
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                np.savez(path, **cache[ckey])
    cur = cache[ckey]
    if row.kind == "weights_only":
        return {"label": demos.action, "weight": cur["weight"], "curated": cur["target"], "w": cur["weight"]}
    if row.kind.startswith("curated_rw"):  # exploration: weight of repaired labels lifted toward 1
        lift = float(row.kind[len("curated_rw") :])
        w = cur["weight"] + (1 - cur["weight"]) * lift
        return {"label": cur["target"], "weight": w, "curated": cur["target"], "w": cur["weight"]}
    if row.kind == "repair_only" or (row.kind == "pacer" and not row.weighted_loss):
        return {"label": cur["target"], "weight": np.ones(n), "curated": cur["target"], "w": cur["weight"]}
    return {"label": cur["target"], "weight": cur["weight"], "curated": cur["target"], "w": cur["weight"]}


def label_quality(demos: Demos, label: np.ndarray, weight: np.ndarray) -> dict[str, float]:
    """Detection of the slips by w, label error against the clean command, corrective-gain retention."""
    bad = demos.corrupted
    out: dict[str, float] = {}
    if bad.any() and (~bad).any():
        det = detection_metrics(weight, bad)
        out.update(auroc=det["auroc"], precision=det["precision"], recall=det["recall"])
    err = np.linalg.norm(label - demos.clean_action, axis=1)
    out["label_err_clean"] = float(err[~bad].mean())
    out["label_err_slip"] = float(err[bad].mean()) if bad.any() else float("nan")
    out["w_clean_mean"] = float(weight[~bad].mean())
    out["w_clean_low"] = float(np.mean(weight[~bad] < 0.5))
    true_gain = corrective_gain(demos.clean_action, demos)
    out["gain_retention"] = corrective_gain(label, demos) / true_gain
    return out


def rollout(policies: Policies, regime: Regime, seeds: list[int], n_rollouts: int, horizon: int) -> dict:
    """Closed-loop rollouts of all K models: x_{t+1} = x_t + f(x_t) dt from the path start (+ noise)."""
    k = len(seeds)
    start = reference(np.zeros(1), regime.dim)[0]
    noise = np.stack(
        [np.random.default_rng([s, 7]).normal(0, 0.003, (n_rollouts, regime.dim)) for s in seeds]
    )
    x = torch.tensor(start[None, None] + noise, dtype=torch.float32)
    _, ref = dense_reference(regime.dim)
    lo = torch.tensor(ref.min(0) - WORKSPACE_MARGIN, dtype=torch.float32)
    hi = torch.tensor(ref.max(0) + WORKSPACE_MARGIN, dtype=torch.float32)
    traj = np.empty((k, n_rollouts, horizon, regime.dim))
    with torch.no_grad():
        for t in range(horizon):
            traj[:, :, t] = x.numpy()
            x = torch.clamp(x + policies.act(x) / FPS, lo, hi)  # the table's edges stop a runaway policy
    m = path_metrics(traj, regime.dim)
    dev, prog = m["dev"], m["progress"]
    reached = prog >= 0.99
    end = np.where(reached.any(-1), reached.argmax(-1) + 1, horizon)  # frames until the arc is swept
    t_idx = np.arange(horizon)
    valid = t_idx[None, None, :] < end[..., None]
    rmse = np.sqrt((dev**2 * valid).sum(-1) / valid.sum(-1))
    max_dev = np.where(valid, dev, 0.0).max(-1)
    return {
        "rmse": rmse.mean(1),
        "max_dev": max_dev.mean(1),
        "progress": prog[..., -1].mean(1),
        "traj": traj,
    }


@dataclass
class CellResult:
    regime: Regime
    seeds: tuple[int, ...]
    rows: tuple[str, ...]
    rmse: dict[int, np.ndarray] = field(default_factory=dict)  # budget -> (rows, seeds)
    max_dev: dict[int, np.ndarray] = field(default_factory=dict)
    progress: dict[int, np.ndarray] = field(default_factory=dict)
    quality: dict[str, list[dict[str, float]]] = field(default_factory=dict)  # row -> per seed
    seconds: float = 0.0

    def to_json(self) -> dict:
        return {
            "regime": dataclasses.asdict(self.regime),
            "seeds": list(self.seeds),
            "rows": list(self.rows),
            "rmse": {str(b): v.tolist() for b, v in self.rmse.items()},
            "max_dev": {str(b): v.tolist() for b, v in self.max_dev.items()},
            "progress": {str(b): v.tolist() for b, v in self.progress.items()},
            "quality": self.quality,
            "seconds": self.seconds,
        }

    @classmethod
    def merge(cls, parts: list[CellResult]) -> CellResult:
        """One cell's result from runs of the same rows on disjoint seeds (in the order given): a model
        depends on its own seed only, so this equals one run of every seed."""
        first = parts[0]
        if any(p.regime != first.regime or p.rows != first.rows for p in parts):
            raise ValueError("merge: the parts must be the same cell with the same rows")

        def cat(name: str) -> dict[int, np.ndarray]:  # (rows, seeds) arrays per budget, seeds side by side
            budgets = getattr(first, name)
            return {b: np.concatenate([getattr(p, name)[b] for p in parts], axis=1) for b in budgets}

        return cls(
            regime=first.regime,
            seeds=tuple(s for p in parts for s in p.seeds),
            rows=first.rows,
            rmse=cat("rmse"),
            max_dev=cat("max_dev"),
            progress=cat("progress"),
            quality={r: [q for p in parts for q in p.quality[r]] for r in first.rows},
            seconds=sum(p.seconds for p in parts),
        )

    @classmethod
    def from_json(cls, d: dict) -> CellResult:
        return cls(
            regime=Regime(**d["regime"]),
            seeds=tuple(d["seeds"]),
            rows=tuple(d["rows"]),
            rmse={int(b): np.asarray(v) for b, v in d["rmse"].items()},
            max_dev={int(b): np.asarray(v) for b, v in d["max_dev"].items()},
            progress={int(b): np.asarray(v) for b, v in d["progress"].items()},
            quality=d["quality"],
            seconds=d["seconds"],
        )


def distinct_jobs(jobs: list[Job]) -> tuple[list[Job], np.ndarray]:
    """The jobs that differ, and for each job the index of its twin among them. A model's training and
    rollouts depend on its own data and seed only, so two rows with the same labels and weights on a seed
    (e.g. an ablation of the trust alone, now that the default's loss has unit weights) get the same
    numbers from one model."""
    distinct: list[Job] = []
    slot = np.empty(len(jobs), dtype=np.int64)
    for i, job in enumerate(jobs):
        for k, other in enumerate(distinct):
            if (
                other.seed == job.seed
                and other.state is job.state
                and other.raw_action is job.raw_action
                and np.array_equal(other.label, job.label)
                and np.array_equal(other.weight, job.weight)
            ):
                slot[i] = k
                break
        else:
            slot[i] = len(distinct)
            distinct.append(job)
    return distinct, slot


def run_cell(
    regime: Regime,
    rows: tuple[Row, ...],
    seeds: tuple[int, ...],
    *,
    budgets: tuple[int, ...] = BUDGETS,
    n_rollouts: int = 4,
    horizon: int = 320,
    batch: int = 512,
    cache_dir: Path | None = None,
) -> CellResult:
    """Curate, train (one batched run for every row and seed) and roll out one cell."""
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    jobs: list[Job] = []
    quality: dict[str, list[dict[str, float]]] = {r.name: [] for r in rows}
    for seed in seeds:
        demos = make_demos(regime, seed)
        cache: dict = {}
        key = json.dumps(dataclasses.asdict(regime), sort_keys=True) + f"|{seed}"
        for row in rows:
            lab = labels_for(row, demos, cache, cache_dir, key)
            jobs.append(Job(demos.state, lab["label"], lab["weight"], demos.action, seed))
            if "curated" in lab:
                q = label_quality(demos, lab["label"], lab["weight"])
                if row.kind != "curated":  # detection of the curation's own weights
                    q.update(
                        {
                            k: v
                            for k, v in label_quality(demos, lab["curated"], lab["w"]).items()
                            if k in ("auroc", "precision", "recall", "w_clean_mean", "w_clean_low")
                        }
                    )
                quality[row.name].append(q)
            else:
                quality[row.name].append(label_quality(demos, lab["label"], lab["weight"]))
    distinct, slot = distinct_jobs(jobs)
    policies = train(distinct, budgets, batch=batch)
    res = CellResult(regime, tuple(seeds), tuple(r.name for r in rows), quality=quality)
    row_major = [i * len(rows) + j for j in range(len(rows)) for i in range(len(seeds))]  # (row, seed)
    order = slot[row_major]  # rows whose labels and weights are another row's share its model
    for b in budgets:
        m = rollout(policies[b], regime, [job.seed for job in distinct], n_rollouts, horizon)
        shape = (len(rows), len(seeds))
        res.rmse[b] = m["rmse"][order].reshape(shape)
        res.max_dev[b] = m["max_dev"][order].reshape(shape)
        res.progress[b] = m["progress"][order].reshape(shape)
    res.seconds = time.perf_counter() - t0
    return res
