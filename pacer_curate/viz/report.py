"""``pacer-curate report OUT_REPO --out report.html``: a static picture of a curation (matplotlib).

Figures: the ribbon (per-bin median action +- MAD and median magnitudes against phase, Sec. 3.3), the
trust heat map (episodes x phase, Sec. 3.4), the per-episode summary, the worst down-weighted segments (raw
action vs repaired target, Sec. 3.5) and, for 2-D/3-D positions, the paths coloured by trust (paper Fig. 1).
``.html`` embeds one PNG per figure (base64, self-contained); ``.png`` stacks all figures in one image.

A large dataset would give unreadable pages (26 action dimensions: 26 small ribbon panels; 100 episodes: 100
thin bars), so the figures show at most :data:`MAX_DIMS` action dimensions (the most varying) and
:data:`MAX_EPISODES` episodes (the worst), unless ``--dims`` / ``--episodes`` choose; the page says what it
left out. The summary line always counts the whole dataset.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import typer  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.figure import Figure, SubFigure  # noqa: E402

from pacer_curate.viz import paths as P  # noqa: E402
from pacer_curate.viz.data import CuratedDataset, load_curated  # noqa: E402
from pacer_curate.viz.summary import (  # noqa: E402
    DEFAULT_THRESHOLD,
    downweighted_segments,
    episode_groups,
    episode_summary,
    format_ranges,
    phase_quality,
    position_dims,
    position_values,
    ribbon_groups,
    ribbon_matrix,
    weight_heatmap,
    worst_episodes,
)

Canvas = Figure | SubFigure
MAX_EPISODE_LINES = 30
"""The ribbon figure draws at most this many episodes' raw actions behind the median (for legibility)."""
MAX_DIMS = 6
"""Without ``--dims``, the figures show at most this many action dimensions: the most varying ones."""
MAX_EPISODES = 30
"""Without ``--episodes``, the figures and tables show at most this many episodes: the worst ones."""


@dataclass(frozen=True)
class Selection:
    """What the figures show: action dimensions and episodes, and one line each saying what was left out."""

    dims: list[int]
    episodes: list[int]
    notes: list[str]


def _tokens(text: str, option: str, example: str) -> list[str]:
    tokens = [t.strip() for t in text.split(",") if t.strip()]
    if not tokens:
        raise ValueError(f"{option} {text!r} selects nothing: pass e.g. {option} {example}")
    return tokens


def _int_or_range(token: str, option: str, example: str) -> list[int]:
    """``"7"`` -> [7], ``"0-9"`` -> [0..9]; anything else is a one-line ValueError."""
    lo, sep, hi = token.partition("-")
    try:
        if not sep:
            return [int(token)]
        first, last = int(lo), int(hi)
    except ValueError:
        raise ValueError(
            f"{option}: {token!r} is not an index or a range: pass e.g. {option} {example}"
        ) from None
    if last < first:
        raise ValueError(
            f"{option}: the range {token!r} is empty: write it low-high, e.g. {option} {example}"
        )
    return list(range(first, last + 1))


def parse_episodes(text: str) -> list[int]:
    """``"0-9,15"`` -> [0, ..., 9, 15] (sorted, unique)."""
    out: set[int] = set()
    for token in _tokens(text, "--episodes", "0-9,15"):
        out.update(_int_or_range(token, "--episodes", "0-9,15"))
    return sorted(out)


def parse_dims(text: str, names: list[str]) -> list[int]:
    """``"0,3,5"``, ``"0-2"`` or action names (``"vx,vy"``) -> sorted unique dimension indices."""
    out: set[int] = set()
    for token in _tokens(text, "--dims", "0,3,5"):
        out.update([names.index(token)] if token in names else _int_or_range(token, "--dims", "0,3,5"))
    bad = sorted(j for j in out if not 0 <= j < len(names))
    if bad:
        shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
        raise ValueError(
            f"--dims: action dimension(s) {bad} do not exist: choose among 0-{len(names) - 1} or the names "
            f"{shown}"
        )
    return sorted(out)


def most_varying(ds: CuratedDataset, k: int) -> list[int]:
    """The ``k`` action dimensions with the largest standard deviation of the raw action (sorted by index)."""
    spread = np.nan_to_num(np.nanstd(ds.raw_action, axis=0), nan=-1.0)
    order = sorted(range(len(spread)), key=lambda j: (-spread[j], j))
    return sorted(order[:k])


def choose(
    ds: CuratedDataset, threshold: float, *, dims: str | None = None, episodes: str | None = None
) -> Selection:
    """The dimensions and episodes the report shows (``--dims`` / ``--episodes``, or the default caps)."""
    names, all_dims = ds.action_names, list(range(ds.raw_action.shape[1]))
    notes = []
    if dims is not None:
        shown_dims = parse_dims(dims, names)
        why = "chosen with --dims"
    elif len(all_dims) > MAX_DIMS:
        shown_dims = most_varying(ds, MAX_DIMS)
        why = (
            f"the {MAX_DIMS} with the largest spread (std) of the raw action; choose others with --dims 0,3,5"
        )
    else:
        shown_dims, why = all_dims, ""
    if len(shown_dims) < len(all_dims):
        left = [j for j in all_dims if j not in shown_dims]
        notes.append(
            f"Action dimensions: {len(shown_dims)} of {len(all_dims)} shown "
            f"({', '.join(names[j] for j in shown_dims)}), {why}. Left out: {format_ranges(left)}."
        )
    all_episodes = [int(e) for e in ds.episodes]
    if episodes is not None:
        shown_episodes = parse_episodes(episodes)
        ds.select(shown_episodes)  # a one-line ValueError naming unknown episodes
        why = "chosen with --episodes"
    elif len(all_episodes) > MAX_EPISODES:
        shown_episodes = sorted(worst_episodes(ds, threshold)[:MAX_EPISODES])
        why = (
            f"the {MAX_EPISODES} worst (highest fraction of frames with w < {threshold:g}); "
            "choose others with --episodes 0-9"
        )
    else:
        shown_episodes, why = all_episodes, ""
    if len(shown_episodes) < len(all_episodes):
        left = sorted(set(all_episodes) - set(shown_episodes))
        notes.append(
            f"Episodes: {len(shown_episodes)} of {len(all_episodes)} shown "
            f"({format_ranges(shown_episodes)}), {why}. Left out: {format_ranges(left)}."
        )
    return Selection(dims=shown_dims, episodes=shown_episodes, notes=notes)


def _rgb(colour: tuple) -> tuple:
    return tuple(c / 255 for c in colour)


def _ribbon_grid(d_a: int) -> tuple[int, int]:
    """(columns, rows) of the ribbon figure: one panel per action dimension plus the magnitudes."""
    ncols = min(d_a + 1, 4)
    return ncols, -(-(d_a + 1) // ncols)


def draw_ribbon(fig: Canvas, ds: CuratedDataset, threshold: float, dims: list[int] | None = None) -> None:
    """Per action dimension (``dims``, default all): alpha_a[b] +- MAD[b] over the raw actions against phase;
    then beta_a, beta_s."""
    groups = ribbon_groups(ds)
    d_a = ds.raw_action.shape[1]
    dims = list(range(d_a)) if dims is None else dims
    ncols, nrows = _ribbon_grid(len(dims))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(dims) + 1 :]:
        ax.axis("off")
    shown = ds.episodes[:MAX_EPISODE_LINES]
    for j, ax in zip(dims, axes[: len(dims)], strict=True):
        for ep in shown:
            rows = np.flatnonzero(ds.episode == ep)
            ax.plot(ds.phase[rows], ds.raw_action[rows, j], color=_rgb(P.RAW), lw=0.6, alpha=0.5)
            low = rows[ds.weight[rows] < threshold]
            ax.scatter(ds.phase[low], ds.raw_action[low, j], color=_rgb(P.DOWN), s=4, zorder=3)
        for g, rib in groups.items():
            centre = 0.5 * (rib["phase_lo"].to_numpy(float) + rib["phase_hi"].to_numpy(float))
            median = ribbon_matrix(rib["alpha_a"], d_a)[:, j]
            mad = rib["mad"].to_numpy(float)
            label = "ribbon median" if len(groups) == 1 else f"ribbon {P.group_name(g)}"
            ax.fill_between(centre, median - mad, median + mad, color=_rgb(P.BAND), alpha=0.6, lw=0)
            ax.plot(centre, median, color=_rgb(P.MEDIAN), lw=2, label=label)
        ax.set(title=f"action {ds.action_names[j]}", xlabel="phase")
    axes[0].legend(loc="best", fontsize=7)
    ax = axes[len(dims)]
    for g, rib in groups.items():
        centre = 0.5 * (rib["phase_lo"].to_numpy(float) + rib["phase_hi"].to_numpy(float))
        suffix = "" if len(groups) == 1 else f" {P.group_name(g)}"
        ax.plot(centre, rib["beta_a"].to_numpy(float), color=_rgb(P.MEDIAN), label=f"beta_a{suffix}")
        if "beta_s" in rib:
            ax.plot(centre, rib["beta_s"].to_numpy(float), color=_rgb(P.REPAIRED), label=f"beta_s{suffix}")
    ax.set(title="median magnitudes", xlabel="phase")
    if groups:
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(f"Ribbon: per-phase median +- MAD (grey: raw actions, red: w < {threshold:g})")


def draw_heatmap(fig: Canvas, ds: CuratedDataset, threshold: float) -> None:
    """Mean trust per (episode, phase bin); grey where an episode has no frame in the bin."""
    bins = (
        int(ds.ribbon["bin"].max()) + 1 if ds.ribbon is not None and len(ds.ribbon) else 50
    )  # the ribbon's B
    episodes, matrix = weight_heatmap(ds, bins=max(1, min(bins, 100)))
    ax = fig.subplots()
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="lightgrey")
    image = ax.imshow(
        np.ma.masked_invalid(matrix),
        aspect="auto",
        cmap=cmap,
        vmin=0,
        vmax=1,
        extent=(0, 1, len(episodes), 0),
    )
    if ds.corrupted is not None and ds.corrupted.any():
        _, truth = weight_heatmap(ds, bins=matrix.shape[1], values=ds.corrupted)
        rows, cols = np.nonzero(np.nan_to_num(truth) >= 0.5)
        ax.scatter((cols + 0.5) / matrix.shape[1], rows + 0.5, s=12, c="black", marker="x", lw=0.8)
        ax.set_title("x: ground truth corrupted", loc="right", fontsize=8)
    step = max(1, len(episodes) // 20)
    ax.set_yticks(np.arange(0, len(episodes), step) + 0.5, [str(e) for e in episodes[::step]])
    ax.set(
        xlabel="phase",
        ylabel="episode",
        title=f"Trust w per episode and phase (w < {threshold:g} is red-ish)",
    )
    fig.colorbar(image, ax=ax, label="mean w in bin")


def draw_summary(fig: Canvas, ds: CuratedDataset, threshold: float) -> None:
    """Mean trust and fraction of frames with w < threshold, per episode."""
    summary = episode_summary(ds, threshold)
    left, right = fig.subplots(1, 2)
    x = np.arange(len(summary))  # one bar per shown episode, labelled with its index (gaps allowed)
    step = max(1, len(x) // 30)
    labels = [str(e) for e in summary["episode"]]
    for ax, column, colour, title in (
        (left, "mean_weight", P.WEIGHT, "mean trust w"),
        (right, "fraction_downweighted", P.DOWN, f"fraction of frames with w < {threshold:g}"),
    ):
        ax.bar(x, summary[column], color=_rgb(colour))
        ax.set_xticks(x[::step], labels[::step], rotation=90 if len(x) > 15 else 0, fontsize=7)
        ax.set(title=title, xlabel="episode", ylim=(0, 1))


def draw_worst_segments(
    fig: Canvas, ds: CuratedDataset, threshold: float, top: int = 6, dims: list[int] | None = None
) -> None:
    """The ``top`` most severe down-weighted segments: raw action and repaired target (of ``dims``, default
    all) around each."""
    dims = list(range(ds.raw_action.shape[1])) if dims is None else dims
    segments = downweighted_segments(ds, threshold).head(top)
    if segments.empty:
        ax = fig.subplots()
        ax.axis("off")
        ax.text(0.5, 0.5, f"no frame with w < {threshold:g}", ha="center", va="center")
        fig.suptitle("Worst segments")
        return
    axes = np.atleast_1d(fig.subplots(1, len(segments), squeeze=False)[0])
    for ax, seg in zip(axes, segments.itertuples(), strict=True):
        rows = np.flatnonzero(ds.episode == seg.episode)
        frames = ds.frame_index[rows]
        pad = max(5, seg.frames)
        near = rows[(frames >= seg.start_frame - pad) & (frames <= seg.end_frame + pad)]
        ax.axvspan(seg.start_frame, seg.end_frame, color=_rgb(P.DOWN), alpha=0.15, lw=0)
        for j in dims:
            raw = ax.plot(ds.frame_index[near], ds.raw_action[near, j], color=_rgb(P.RAW), lw=1)
            rep = ax.plot(ds.frame_index[near], ds.target[near, j], color=_rgb(P.REPAIRED), lw=1)
        twin = ax.twinx()
        twin.plot(ds.frame_index[near], ds.weight[near], color=_rgb(P.WEIGHT), lw=1, ls="--")
        twin.set_ylim(0, 1.05)
        ax.set(
            title=f"ep {seg.episode}, frames {seg.start_frame}-{seg.end_frame}\nmean w {seg.mean_weight:.2f}"
        )
        ax.set_xlabel("frame_index")
    axes[0].legend([raw[0], rep[0]], ["raw action a", "repaired y*"], fontsize=7, loc="best")
    fig.suptitle("Worst down-weighted segments (shaded; dashed green: w, right axis)")


def draw_paths(fig: Canvas, ds: CuratedDataset, threshold: float) -> None:
    """Paths in the plane of the first two position axes, coloured by trust, with the ribbon's alpha_s."""
    found = position_values(ds)
    if found is None:  # callers check that a position exists
        return
    source, dims, values = found
    ax = fig.subplots()
    for ep in ds.episodes:
        rows = np.flatnonzero(ds.episode == ep)
        pos = values[rows][:, dims[:2]]
        colours = P.trust_colours(ds.weight[rows], threshold)[:-1] / 255
        ax.add_collection(
            LineCollection(list(np.stack([pos[:-1], pos[1:]], axis=1)), colors=colours, linewidths=1.2)
        )
    if source == "state":
        group_of = episode_groups(ds, list(ribbon_groups(ds)))
        for g, rib in ribbon_groups(ds).items():
            if g not in group_of.values():
                continue
            alpha_s = ribbon_matrix(rib["alpha_s"], values.shape[1])[:, dims[:2]]
            ax.plot(alpha_s[:, 0], alpha_s[:, 1], color=_rgb(P.MEDIAN), lw=2.5, label="ribbon median alpha_s")
        ax.legend(loc="best", fontsize=7)
    names = ds.state_names if source == "state" else ds.action_names
    ax.autoscale()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel=names[dims[0]], ylabel=names[dims[1]], title=f"Paths ({source}); red: w < {threshold:g}")


Spec = tuple[str, str, Callable[[Canvas], None], float]
"""(id, caption, draw, height in inches) of one figure."""


def figures(ds: CuratedDataset, threshold: float, dims: list[int] | None = None) -> list[Spec]:
    """Every figure the report holds for ``ds`` (action dimensions ``dims``, default all)."""
    dims = list(range(ds.raw_action.shape[1])) if dims is None else dims
    out: list[Spec] = []
    if ribbon_groups(ds):
        out.append(
            (
                "ribbon",
                "Ribbon: per-phase median action +- MAD",
                lambda f: draw_ribbon(f, ds, threshold, dims),
                3.6 * _ribbon_grid(len(dims))[1],
            )
        )
    out += [
        (
            "heatmap",
            "Trust heat map (episodes x phase)",
            lambda f: draw_heatmap(f, ds, threshold),
            max(3.8, 1.6 + 0.13 * len(ds.episodes)),
        ),
        ("summary", "Per-episode summary", lambda f: draw_summary(f, ds, threshold), 3.0),
        (
            "worst_segments",
            "Worst down-weighted segments",
            lambda f: draw_worst_segments(f, ds, threshold, dims=dims),
            3.4,
        ),
    ]
    if position_dims(ds) is not None:
        out.append(
            ("paths", "Paths coloured by trust (paper Fig. 1)", lambda f: draw_paths(f, ds, threshold), 5.0)
        )
    return out


def _png(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def _table(frame, columns: list[str], formats: dict[str, str]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = []
    for row in frame.itertuples(index=False):
        cells = [format(getattr(row, c), formats.get(c, "")) for c in columns]
        body.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _figure_html(spec: Spec) -> str:
    name, caption, draw, height = spec
    fig = plt.figure(figsize=(12, height), layout="constrained")
    draw(fig)
    data = base64.b64encode(_png(fig)).decode("ascii")
    return (
        f'<figure id="{name}"><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _section(section_id: str, heading: str, body: str) -> str:
    return f'<section id="{section_id}">\n<h2>{html.escape(heading)}</h2>\n{body}\n</section>'


def _summary_html(whole: CuratedDataset, selection: Selection, threshold: float) -> str:
    """The dataset in numbers (all episodes), what the figures leave out, phase quality, reader notes."""
    parts = [
        f"<p>{len(whole.episodes)} episodes, {len(whole.weight)} frames, {whole.raw_action.shape[1]} action "
        f"dimensions; mean trust w = {whole.weight.mean():.3f}; {(whole.weight < threshold).mean():.1%} of "
        f"frames have w &lt; {threshold:g} (down-weighted, red).</p>"
    ]
    if selection.notes:
        items = "".join(f"<li>{html.escape(note)}</li>" for note in selection.notes)
        parts.append(f'<ul id="left_out">{items}</ul>')
    quality = phase_quality(whole.curation)
    if quality:
        items = "".join(
            f"<li>{html.escape(q.line())}"
            + (f'<br><span class="warning">{html.escape(q.warning)}</span>' if q.warning else "")
            + "</li>"
            for q in quality
        )
        parts.append(f'<div id="phase_quality"><h3>Phase quality</h3><ul>{items}</ul></div>')
    if whole.notes:
        items = "".join(f"<li>{html.escape(note)}</li>" for note in whole.notes)
        parts.append(f'<div id="reader_notes"><h3>Notes from the reader</h3><ul>{items}</ul></div>')
    return "\n".join(parts)


_STYLE = """body{font-family:sans-serif;max-width:1250px;margin:auto;padding:0 1em}img{max-width:100%}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}
.warning{color:#b00}"""


def write_report(
    dataset_root: Path,
    out: Path,
    *,
    threshold: float = DEFAULT_THRESHOLD,
    dims: str | None = None,
    episodes: str | None = None,
    log: Callable[[str], None] | None = None,
) -> list[str]:
    """Write the report for the curated dataset at ``dataset_root``; returns the ids of the figures drawn.

    ``dims`` (``"0,3,5"``, ``"0-2"`` or names) and ``episodes`` (``"0-9,15"``) choose what the figures show;
    by default at most :data:`MAX_DIMS` dimensions and :data:`MAX_EPISODES` episodes. ``log`` gets one line
    per thing left out.
    """
    suffix = out.suffix.lower()
    if suffix not in (".html", ".htm", ".png"):
        raise ValueError(f"--out {out}: the report must end in .html or .png (e.g. --out report.html)")
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be in [0, 1], got {threshold}: pass e.g. --threshold 0.5")
    whole = load_curated(dataset_root)
    selection = choose(whole, threshold, dims=dims, episodes=episodes)
    for note in selection.notes:
        (log or (lambda _: None))(note)
    ds = whole.select(selection.episodes)
    specs = figures(ds, threshold, selection.dims)
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".png":
        fig = plt.figure(figsize=(12, sum(h for *_, h in specs)), layout="constrained")
        subs = np.atleast_1d(cast(Any, fig.subfigures(len(specs), 1, height_ratios=[h for *_, h in specs])))
        for sub, (_, _, draw, _) in zip(subs, specs, strict=True):
            draw(sub)
        out.write_bytes(_png(fig))
        return [name for name, *_ in specs]
    rendered = {spec[0]: _figure_html(spec) for spec in specs}
    summary = episode_summary(ds, threshold)
    worst = summary.set_index("episode").loc[worst_episodes(ds, threshold)].reset_index().head(20)
    segments = downweighted_segments(ds, threshold).head(20)
    fmt = {"mean_weight": ".3f", "fraction_downweighted": ".1%", "fraction_corrupted": ".1%"}
    fmt |= {"phase_lo": ".2f", "phase_hi": ".2f"}
    episode_columns = ["episode", "frames", "mean_weight", "fraction_downweighted", "segments"]
    if "fraction_corrupted" in summary:  # ground truth of synthetic/recipe datasets
        episode_columns.append("fraction_corrupted")
    segment_columns = ["episode", "start_frame", "end_frame", "frames", "phase_lo", "phase_hi", "mean_weight"]
    title = f"PACER curation report: {html.escape(Path(dataset_root).resolve().name)}"
    sections = [_section("section-summary", "Summary", _summary_html(whole, selection, threshold))]
    sections.append(
        _section(
            "section-ribbon",
            "Ribbon",
            rendered.get("ribbon", "<p>No ribbon: meta/pacer/ribbon.parquet is missing or empty.</p>"),
        )
    )
    sections.append(
        _section(
            "section-trust",
            "Per-episode trust",
            f"{rendered['heatmap']}\n{rendered['summary']}\n"
            f'<h3 id="worst_episodes">Worst episodes</h3>\n{_table(worst, episode_columns, fmt)}',
        )
    )
    sections.append(
        _section(
            "section-segments",
            "Down-weighted segments",
            f"{rendered['worst_segments']}\n"
            f'<h3 id="worst_segments_table">Worst segments</h3>\n{_table(segments, segment_columns, fmt)}',
        )
    )
    if "paths" in rendered:
        sections.append(_section("section-paths", "Paths", rendered["paths"]))
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>{_STYLE}</style>
</head><body><h1>{title}</h1>
{chr(10).join(sections)}
</body></html>
"""
    out.write_text(page)
    return [name for name, *_ in specs]


app = typer.Typer(add_completion=False, help="Write a static report (HTML or PNG) of a curated dataset.")


@app.command()
def report(
    dataset: Annotated[Path, typer.Argument(help="The curated dataset (OUT of `pacer-curate IN OUT`).")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="report.html (self-contained) or report.png.")
    ] = Path("report.html"),
    threshold: Annotated[
        float, typer.Option(help="Frames with trust w below this count as down-weighted.")
    ] = (DEFAULT_THRESHOLD),
    dims: Annotated[
        str | None,
        typer.Option(
            help=f"Action dimensions to draw: indices, ranges or names, e.g. 0,3,5 (default: the {MAX_DIMS} "
            "most varying)."
        ),
    ] = None,
    episodes: Annotated[
        str | None,
        typer.Option(help=f"Episodes to draw, e.g. 0-9,15 (default: the {MAX_EPISODES} worst)."),
    ] = None,
) -> None:
    """Draw the ribbon, the trust heat map and the worst segments of DATASET into one file."""
    try:
        drawn = write_report(
            dataset, out, threshold=threshold, dims=dims, episodes=episodes, log=lambda line: typer.echo(line)
        )
    except ValueError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from None
    typer.echo(f"wrote {out} ({', '.join(drawn)})")
