"""The phase on the synthetic sets: regenerates two sections of docs/phase.md.

    python -m benchmarks.phase_sets                 # all sets, rewrites the two sections of docs/phase.md
    python -m benchmarks.phase_sets --out X.md      # the same sections of another markdown file
    python -m benchmarks.phase_sets --print         # (or --out -) the sections to stdout, no file changed
    python -m benchmarks.phase_sets --quick         # tiny sets and a short phase: a smoke test (stdout)
    python -m benchmarks.phase_sets --raw R.json    # also keep the measurements ...
    python -m benchmarks.phase_sets --render-only R.json   # ... and render the sections from them again

Section ``## Acceptance on the synthetic sets``: on the five sets of :mod:`pacer_curate.synthetic` and
:mod:`pacer_curate.synthetic_tasks` (default size, ``seed=1``), the paper's phase
(``CurationConfig.from_preset('paper').phase``) with its quality report, and what ``method='auto'`` (the
default ``PhaseConfig()``) picks; then the same on the smaller sets of the tests (60-step phase, B = 48).
Section ``## Speed of the learned phase``: ``method='learned'`` (``global``) with ``early_stop`` 0 and 0.002
on the same sets plus :func:`benchmarks.scale.make_arrays` (200, 180, 14): Adam steps run, wall seconds of
:func:`pacer_curate.phase.ranking_scores`, Kendall tau against the frame index, error against the true phase.
The phase uses ``CurationConfig().seed`` (0) and ``CurationConfig().bins`` (96), as ``curate`` does.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from pacer_curate import phase as phase_module
from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.phase import estimate_phase_report, normalise_scores, ranking_scores
from pacer_curate.phase_quality import NET_PROGRESS, kendall_tau
from pacer_curate.synthetic import SyntheticDemos, make_demos
from pacer_curate.synthetic_tasks import (
    make_gait_demos,
    make_loop_demos,
    make_offset_demos,
    make_return_home_demos,
)

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "phase.md"
ACCEPTANCE = "## Acceptance on the synthetic sets (`pacer_curate.synthetic_tasks`)"
SPEED = "## Speed of the learned phase: `--phase-early-stop`"
SET_SEED = 1
"""``seed`` of every synthetic set (the demos); the phase itself uses ``CurationConfig().seed``."""
EARLY_STOPS = (0.0, 0.002)
"""``early_stop`` of the two runs per set in the speed table."""
SCALE_SET = (200, 180, 14)
"""demos, frames, dims of the :func:`benchmarks.scale.make_arrays` set of the speed table."""
TEST_PHASE: dict[str, Any] = dict(steps=60, pairs_per_step=512)
"""The tests' short learned phase (``FAST`` of tests/engine/test_phase_methods.py) ..."""
TEST_BINS = 48
"""... and their B."""
QUICK_PHASE: dict[str, Any] = dict(steps=60, pairs_per_step=128)
"""--quick: the learned phase of every run (a smoke test, not a measurement)."""
QUICK_SET: dict[str, Any] = dict(n_demos=4, frames=(40, 60))
"""--quick: the size of every set."""
QUICK_SCALE = (6, 50, 4)


@dataclass(frozen=True)
class PhaseSet:
    """One synthetic set: its generator, what it is, and the smaller variant the tests use (if any)."""

    name: str
    what: str
    make: Callable[..., SyntheticDemos]
    cyclic: bool = False
    test: dict[str, Any] | None = None
    quick: dict[str, Any] = field(default_factory=lambda: dict(QUICK_SET))


SETS = (
    PhaseSet("make_demos", "non-closed path", make_demos),
    PhaseSet(
        "make_return_home_demos",
        "return home",
        make_return_home_demos,
        test=dict(n_demos=6, frames=(120, 180)),
    ),
    PhaseSet("make_loop_demos", "full loop", make_loop_demos, test=dict(n_demos=6, frames=(120, 180))),
    PhaseSet(
        "make_gait_demos",
        "periodic gait, 3-6 cycles",
        make_gait_demos,
        cyclic=True,
        test=dict(n_demos=6, frames=(160, 240)),
        quick=dict(n_demos=4, frames=(60, 90)),
    ),
    PhaseSet(
        "make_offset_demos",
        "per-demo offsets",
        make_offset_demos,
        test=dict(n_demos=8, dim=26, frames=(100, 150)),
    ),
)
"""The five sets of the acceptance table (tests/engine/test_phase_methods.py for the smaller ones)."""


@dataclass(frozen=True)
class Data:
    """Frames of one set in (episode, frame) order; ``truth`` is None where the set has no true phase."""

    label: str
    state: np.ndarray
    episode: np.ndarray
    truth: np.ndarray | None
    cyclic: bool = False


def _size(name: str, episode: np.ndarray, dims: int) -> str:
    lengths = np.bincount(np.unique(episode, return_inverse=True)[1])
    frames = f"{lengths.min()}" if lengths.min() == lengths.max() else f"{lengths.min()}-{lengths.max()}"
    return f"{name} ({len(lengths)} × {dims}-D, {frames} frames)"


def synthetic(spec: PhaseSet, **kwargs: Any) -> Data:
    """``spec.make(seed=SET_SEED, **kwargs)`` with a label naming its size."""
    demos = spec.make(seed=SET_SEED, **kwargs)
    label = _size(f"`{spec.name}`", demos.episode_index, demos.state.shape[1])
    label = label.replace(" (", f" ({spec.what}, ", 1)
    return Data(label, demos.state, demos.episode_index, demos.progress, spec.cyclic)


def scale_set(demos: int, frames: int, dims: int) -> Data:
    """:func:`benchmarks.scale.make_arrays`: a shared non-closed path; it returns no true phase."""
    from benchmarks.scale import make_arrays

    data = make_arrays(demos, frames, dims)
    label = _size(f"`benchmarks.scale.make_arrays({demos}, {frames}, {dims})`", data["episode"], dims)
    return Data(label, data["state"], data["episode"], None)


def plain_error(phase: np.ndarray, truth: np.ndarray) -> float:
    """Mean |tau - true phase| over all frames."""
    return float(np.mean(np.abs(phase - truth)))


def circular_error(phase: np.ndarray, truth: np.ndarray) -> float:
    """Mean |phase - truth| on the circle (cycles) after the best constant offset (the zero is arbitrary);
    tests/engine/test_phase_methods.py uses it too."""
    diff = np.mod(phase - truth, 1.0)
    offset = np.angle(np.mean(np.exp(2j * np.pi * diff))) / (2 * np.pi)
    return float(np.mean(np.abs(np.mod(diff - offset + 0.5, 1.0) - 0.5)))


@contextmanager
def counting_adam_steps() -> Iterator[list[int]]:
    """Count the calls of :meth:`pacer_curate.phase.Adam.step` inside the block (``counter[0]``)."""
    counter = [0]
    original = phase_module.Adam.step

    def step(self: phase_module.Adam, grads: list[np.ndarray]) -> None:
        counter[0] += 1
        original(self, grads)

    setattr(phase_module.Adam, "step", step)  # noqa: B010 (an attribute of a class, on purpose)
    try:
        yield counter
    finally:
        setattr(phase_module.Adam, "step", original)  # noqa: B010


# ------------------------------------------------------------------------------------------- measuring


@dataclass(frozen=True)
class Settings:
    """What one run of the benchmark uses (``quick``: tiny sets and a short phase)."""

    quick: bool = False
    seed: int = CurationConfig().seed
    bins: int = CurationConfig().bins

    def phase(self, config: PhaseConfig, **changes: Any) -> PhaseConfig:
        return dataclasses.replace(config, **{**(QUICK_PHASE if self.quick else {}), **changes})

    def sets(self) -> list[Data]:
        return [synthetic(s, **(s.quick if self.quick else {})) for s in SETS]

    def test_sets(self) -> list[Data]:
        return [synthetic(s, **(s.quick if self.quick else s.test)) for s in SETS if s.test is not None]


def _paper_cell(report: dict, error: float) -> str:
    """The paper phase's verdict and the key numbers of its problems, from its quality report."""
    problems = report["problems"]
    tau, tau_min = report["kendall_tau_median"], report["kendall_tau_min"]
    parts = [f"tau {tau:.4f}" if tau is not None else "tau n/a"]
    if tau_min is not None and tau_min < report["thresholds"]["min_tau"]:
        parts[0] += f" (min {tau_min:.4f})"
    if report["net_progress_median"] < NET_PROGRESS and not report["cyclic"]:
        parts.append(f"net progress {report['net_progress_median']:.2f}")
    spans = list(report["bin_span"].values())
    if "compressed" in problems:
        parts.append(f"span {min(spans):.2f}-{max(spans):.2f}")
    elif report["bin_span_min"] < report["thresholds"]["min_span"]:
        parts.append(f"span ≥ {report['bin_span_min']:.2f}")
    if "periodic" in problems:
        parts.append(f"{report['periodic']['cycles_median']:.1f} cycles per demo")
    if "unsupported" in problems:
        parts.append(f"{report['frac_without_support']:.0%} of frames without support")
    parts.append(f"error {error:.3f}")
    also = f" (also {', '.join(problems[1:])})" if len(problems) > 1 else ""
    return f"{report['verdict']}{also}: {', '.join(parts)}"


def _auto_cells(data: Data, phase: np.ndarray, report: dict, settings: Settings, config: PhaseConfig) -> dict:
    """What auto picked (checked bit for bit against ``method='learned'`` where it picked the learned phase),
    its tau, error (circular for the cyclic phase) and narrowest span."""
    method = report["method"]
    pick = method
    if method == "learned":
        learned_cfg = dataclasses.replace(config, method="learned", normalise=report["normalise"])
        learned, _ = estimate_phase_report(
            data.state, data.episode, learned_cfg, settings.seed, settings.bins
        )
        same = np.array_equal(learned, phase)
        pick = f"learned ({report['normalise']}), {'bit-identical' if same else 'NOT bit-identical'}"
    tau = report["kendall_tau_median"]
    tau_text = "n/a" if tau is None else f"{tau:.4f}" + (" (unwrapped)" if report["cyclic"] else "")
    if data.truth is None:
        error = "—"
    elif report["cyclic"]:
        error = f"{circular_error(phase, data.truth):.3f} cycles"
    else:
        error = f"{plain_error(phase, data.truth):.3f}"
    return dict(pick=pick, tau=tau_text, error=error, span=f"{report['bin_span_min']:.2f}")


def acceptance_rows(settings: Settings) -> list[dict]:
    """Per set: the paper phase's cell and auto's cells."""
    paper = settings.phase(CurationConfig.from_preset("paper").phase)
    auto = settings.phase(PhaseConfig())
    rows = []
    for data in settings.sets():
        assert data.truth is not None
        p_phase, p_report = estimate_phase_report(
            data.state, data.episode, paper, settings.seed, settings.bins
        )
        a_phase, a_report = estimate_phase_report(
            data.state, data.episode, auto, settings.seed, settings.bins
        )
        rows.append(
            dict(
                set=data.label,
                paper=_paper_cell(p_report, plain_error(p_phase, data.truth)),
                **_auto_cells(data, a_phase, a_report, settings, auto),
            )
        )
        print(f"acceptance: {data.label}: {rows[-1]['paper']} | {rows[-1]['pick']}", file=sys.stderr)
    return rows


def small_rows(settings: Settings) -> list[dict]:
    """The tests' smaller sets: auto with their 60-step phase and B = 48 (seed 0, as their ``curate``)."""
    small = dataclasses.replace(settings, bins=TEST_BINS)
    config = PhaseConfig(**(QUICK_PHASE if settings.quick else TEST_PHASE))
    rows = []
    for data in settings.test_sets():
        phase, report = estimate_phase_report(data.state, data.episode, config, small.seed, small.bins)
        rows.append(dict(set=data.label, **_auto_cells(data, phase, report, small, config)))
    return rows


def speed_rows(settings: Settings) -> list[dict]:
    """Per set and ``early_stop``: Adam steps, seconds of ranking_scores, tau median / min, error."""
    sets = settings.sets() + [scale_set(*(QUICK_SCALE if settings.quick else SCALE_SET))]
    warm = sets[0]  # imports and first-call costs out of the timings
    ranking_scores(warm.state, warm.episode, settings.phase(PhaseConfig(), steps=2), settings.seed)
    rows = []
    for data in sets:
        for tol in EARLY_STOPS:
            config = settings.phase(PhaseConfig(), method="learned", normalise="global", early_stop=tol)
            with counting_adam_steps() as steps:
                t0 = time.perf_counter()
                score = ranking_scores(data.state, data.episode, config, settings.seed)
                seconds = time.perf_counter() - t0
            phase = normalise_scores(score, data.episode, "global")
            tau = kendall_tau(phase, data.episode)
            rows.append(
                dict(
                    set=data.label,
                    early_stop=tol,
                    steps=steps[0],
                    max_steps=config.steps,
                    seconds=seconds,
                    tau_median=float(np.nanmedian(tau)),
                    tau_min=float(np.nanmin(tau)),
                    error=None if data.truth is None else plain_error(phase, data.truth),
                )
            )
            print(
                f"speed: {data.label} early_stop={tol:g}: {steps[0]} steps, {seconds:.2f} s", file=sys.stderr
            )
    return rows


# ------------------------------------------------------------------------------------------- rendering


def machine_line(command: str, when: str | None = None) -> str:
    """One sentence: the command and the machine that produced the numbers."""
    when = when or datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = f" ({line.split(':', 1)[1].strip()})"
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"Generated by `{command}` on {platform.machine()}{cpu}, {os.cpu_count()} cores, {when}, "
        f"load average {load:.2f} at the start (other jobs may share the machine)."
    )


WIDTH = 110
"""Prose lines are wrapped at this width, as the rest of docs/phase.md (tables are not)."""


def _wrap(lines: list[str]) -> str:
    """Join ``lines`` with newlines, wrapping every line that is not a table row at :data:`WIDTH`."""
    out = []
    for line in lines:
        if line.startswith("|") or len(line) <= WIDTH:
            out.append(line)
        else:
            out.append(textwrap.fill(line, WIDTH, break_long_words=False, break_on_hyphens=False))
    return "\n".join(out) + "\n"


def render_acceptance(rows: list[dict], tests: list[dict], machine: str, settings: Settings) -> str:
    """The body of the acceptance section: what the columns are, ``machine``, both tables."""
    steps = settings.phase(CurationConfig.from_preset("paper").phase).steps
    lines = [
        f"Each set has {'a tiny size (`--quick`: a smoke test)' if settings.quick else 'its default size'} "
        f"and `seed={SET_SEED}`. The phase uses seed {settings.seed} and "
        f"{settings.bins} bins (`CurationConfig().seed` and `.bins`, as `curate` runs it). The paper "
        f"phase is `CurationConfig.from_preset('paper').phase` (`learned`, `global`, all {steps} steps, no "
        "early stopping); `auto` runs with `PhaseConfig()` (early stopping at "
        f"{PhaseConfig().early_stop:g}). Tau is the per-episode Kendall tau against the frame index, median "
        'over episodes (the report\'s `kendall_tau_median`); "min" is its `kendall_tau_min`, shown where an '
        "episode is below `min_tau`; net progress is `net_progress_median`, shown below "
        f"{NET_PROGRESS:g}; span is the narrowest episode's `bin_span` (shown below `min_span`), or, for a "
        "compressed phase, the range of the episodes' `bin_span`. Error is mean |tau − true phase| over all "
        "frames (the set's `progress`; for the gait, the cycle fraction, compared plainly for a phase that "
        "is not cyclic); for the cyclic phase it is circular, in cycles, after the best constant offset.",
        "",
        machine,
        "",
        "| set | paper phase (`learned`, `global`) | `auto` picks | auto: tau / error / narrowest span |",
        "|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['set']} | {r['paper']} | {r['pick']} | {r['tau']} / {r['error']} / {r['span']} |")
    lines += [
        "",
        '"bit-identical": the phase `auto` returned was checked to be equal, float for float, to '
        "`method='learned'` with the same config and the normalisation `auto` chose.",
        "",
        "The tests in `tests/engine/test_phase_methods.py` and `tests/engine/test_phase_quality.py` check "
        f"the same properties on smaller sets, with a {TEST_PHASE['steps']}-step learned phase "
        f"({TEST_PHASE['pairs_per_step']} pairs per step, otherwise `PhaseConfig()`) and {TEST_BINS} bins; "
        "this table is `auto` on those sets, from the same script:",
        "",
        "| set | `auto` picks | tau | error | narrowest span |",
        "|---|---|---|---|---|",
    ]
    for r in tests:
        lines.append(f"| {r['set']} | {r['pick']} | {r['tau']} | {r['error']} | {r['span']} |")
    return _wrap(lines)


def render_speed(rows: list[dict], machine: str) -> str:
    """The body of the speed section: what early stopping does, ``machine``, the table."""
    full = PhaseConfig()
    lines = [
        f"The learned phase runs at most `--phase-steps` ({full.steps}) Adam steps × "
        f"`--phase-pairs` ({full.pairs_per_step}) pairs. `--phase-early-stop TOL` (not in the paper) stops "
        "once the share of held-out pairs ranked against time falls by less than TOL over "
        f"{phase_module.EARLY_STOP_EVERY} steps. "
        + (
            f"The default TOL is {full.early_stop:g}, so it stops early; "
            if full.early_stop > 0
            else "It is off by default (TOL 0: all steps), and the `paper` preset pins it at 0; "
        )
        + "the table shows what TOL = 0.002 saves and what it costs. The held-out pairs are drawn after the "
        "training pairs, so the steps that run are a prefix of the full run. The logistic loss itself keeps "
        "falling as g_psi grows, so it cannot serve as the stopping signal.",
        "",
        machine,
        "",
        "| set | `early_stop` | Adam steps | `ranking_scores` s | tau median | tau min | error |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        error = "—" if r["error"] is None else f"{r['error']:.3f}"
        lines.append(
            f"| {r['set']} | {r['early_stop']:g} | {r['steps']} | {r['seconds']:.2f} | "
            f"{r['tau_median']:.4f} | {r['tau_min']:.4f} | {error} |"
        )
    by_set: dict[str, dict[float, dict]] = {}
    for r in rows:
        by_set.setdefault(r["set"], {})[r["early_stop"]] = r
    fewer = [s for s, runs in by_set.items() if runs[EARLY_STOPS[1]]["steps"] < runs[EARLY_STOPS[0]]["steps"]]
    lines += [
        "",
        f"`method='learned'`, `normalise='global'`, seed {CurationConfig().seed}, otherwise `PhaseConfig()`. "
        "Adam steps are the calls of `phase.Adam.step`; seconds are the wall time of one "
        "`phase.ranking_scores` call (`time.perf_counter`, after a warm-up call). Tau is the per-episode "
        "Kendall tau against the frame index; error is mean |tau − true phase| (for the gait, against the "
        "cycle fraction; the `make_arrays` set has no true phase). "
        + (
            "On every set, early stopping ran fewer steps than the full run."
            if len(fewer) == len(by_set)
            else "Early stopping ran all the steps on "
            + ", ".join(s.split(" (")[0] for s in by_set if s not in fewer)
            + "."
        ),
    ]
    return _wrap(lines)


def replace_section(text: str, heading: str, body: str) -> str:
    """``text`` with the lines after the line ``heading`` up to the next ``## `` heading (outside code
    fences; or the end) replaced by a blank line, ``body`` and, before a next heading, a blank line. The
    rest of ``text`` is kept byte for byte. Raises ValueError when ``heading`` is not a line of ``text``."""
    lines = text.splitlines(keepends=True)
    try:
        at = next(k for k, line in enumerate(lines) if line.rstrip("\r\n") == heading)
    except StopIteration:
        raise ValueError(f"no line {heading!r} in the text") from None
    end, fence = len(lines), False
    for k in range(at + 1, len(lines)):
        if lines[k].lstrip().startswith("```"):
            fence = not fence
        elif not fence and lines[k].startswith("## "):
            end = k
            break
    new = "\n" + body.strip("\n") + "\n" + ("\n" if end < len(lines) else "")
    head = "".join(lines[: at + 1])
    if not head.endswith("\n"):
        head += "\n"
    return head + new + "".join(lines[end:])


def measure(settings: Settings, command: str) -> dict:
    """All the numbers of both sections, and the sentence naming the command and machine (JSON-able)."""
    machine = machine_line(command)
    speed = speed_rows(settings)
    return dict(
        quick=settings.quick,
        machine=machine,
        speed=speed,
        acceptance=acceptance_rows(settings),
        small=small_rows(settings),
    )


def render_sections(raw: dict) -> dict[str, str]:
    """Both section bodies (without their headings) from :func:`measure`'s dict."""
    settings = Settings(quick=raw["quick"])
    return {
        ACCEPTANCE: render_acceptance(raw["acceptance"], raw["small"], raw["machine"], settings),
        SPEED: render_speed(raw["speed"], raw["machine"]),
    }


def sections(settings: Settings, command: str) -> dict[str, str]:
    """Both section bodies (without their headings), measured now."""
    return render_sections(measure(settings, command))


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o777)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.phase_sets", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="tiny sets and a short phase (a smoke test)")
    parser.add_argument(
        "--out", default=None, help=f"markdown whose two sections to replace (default {DOC}; - = stdout)"
    )
    parser.add_argument("--print", action="store_true", help="print the sections, change no file")
    parser.add_argument("--raw", type=Path, default=None, help="also write the measurements to this JSON")
    parser.add_argument("--render-only", type=Path, default=None, help="render from a --raw JSON instead")
    args = parser.parse_args(argv)
    given = list(sys.argv[1:] if argv is None else argv)
    if args.raw is not None:  # where the JSON copy goes changes no number: not part of the command
        at = given.index("--raw") if "--raw" in given else None
        given = (
            given[:at] + given[at + 2 :]
            if at is not None
            else [g for g in given if not g.startswith("--raw=")]
        )
    command = " ".join(["python -m benchmarks.phase_sets", *given])
    t0 = time.perf_counter()
    if args.render_only:
        raw = json.loads(args.render_only.read_text())
        quick = raw["quick"]
    else:
        quick = args.quick
        raw = measure(Settings(quick=quick), command)
        if args.raw:
            write_atomic(args.raw, json.dumps(raw, indent=1) + "\n")
    bodies = render_sections(raw)
    out = args.out if args.out is not None else (None if quick else str(DOC))
    if args.print or out in (None, "-"):
        sys.stdout.write("".join(f"{heading}\n\n{body}\n" for heading, body in bodies.items()))
    else:
        path = Path(out)
        text = path.read_bytes().decode("utf-8")  # read just before the write: others may edit the file
        for heading, body in bodies.items():
            text = replace_section(text, heading, body)
        write_atomic(path, text)
        print(f"wrote {path}", file=sys.stderr)
    print(f"{command}: {time.perf_counter() - t0:.1f} s wall", file=sys.stderr)


if __name__ == "__main__":
    main()
