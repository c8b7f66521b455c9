"""``pacer-curate inspect OUT_REPO``: the curation's diagnostics in the Rerun viewer.

Logs the ribbon (per-bin medians +- MAD, Sec. 3.3), every episode's raw action, repaired target y* and trust
w (Sec. 3.4-3.5) on the time lines ``frame_index``, ``timestamp`` and ``phase``, down-weighted frames in red
(paper Fig. 1), the path in space for 2-D/3-D positions, the episode's camera frames where the dataset has
videos (an ``AssetVideo`` per file, a ``VideoFrameReference`` per frame) and a per-episode summary. Entity
paths are in :mod:`pacer_curate.viz.paths` and docs/inspect.md. Everything per episode is sent with
``send_columns``.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import typer

from pacer_curate.viz import paths as P
from pacer_curate.viz.data import CuratedDataset, EpisodeVideo, load_curated
from pacer_curate.viz.summary import (
    DEFAULT_THRESHOLD,
    downweighted_segments,
    episode_groups,
    episode_summary,
    phase_quality,
    position_dims,
    position_values,
    ribbon_groups,
    ribbon_matrix,
    worst_episodes,
)

APPLICATION_ID = "pacer_curate"
MAX_EPISODE_TABS = 6
"""The blueprint gets one tab per episode for at most this many (the worst first); all are logged."""


def phase_ticks(phase: np.ndarray) -> np.ndarray:
    """Phase in [0, 1] as the integer ``phase`` time line (see :data:`paths.PHASE_TICKS`)."""
    return np.round(np.asarray(phase, dtype=np.float64) * P.PHASE_TICKS).astype(np.int64)


@functools.lru_cache(maxsize=4096)
def _lines(colour: tuple, name: str, width: float) -> rr.SeriesLines:
    return rr.SeriesLines(colors=[colour], names=[name], widths=[width])


Marker = Literal["circle", "cross"]


@functools.lru_cache(maxsize=4096)
def _points(colour: tuple, name: str, marker: Marker) -> rr.SeriesPoints:
    return rr.SeriesPoints(colors=[colour], names=[name], markers=[marker], marker_sizes=[3.0])


def _series_style(rec: rr.RecordingStream, path: str, colour: tuple, name: str, width: float = 1.5) -> None:
    rec.log(path, _lines(colour, name, width), static=True)  # styles are cached: one per (colour, name)


def _points_style(
    rec: rr.RecordingStream, path: str, name: str, colour: tuple = P.DOWN, marker: Marker = "circle"
) -> None:
    rec.log(path, _points(colour, name, marker), static=True)


def _send_scalars(rec: rr.RecordingStream, path: str, indexes: list, values: np.ndarray) -> None:
    rec.send_columns(
        path, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64))
    )


def _episode_indexes(ds: CuratedDataset, rows: np.ndarray) -> list:
    return [
        rr.TimeColumn("frame_index", sequence=ds.frame_index[rows]),
        rr.TimeColumn("timestamp", duration=ds.timestamp[rows]),
        rr.TimeColumn("phase", sequence=phase_ticks(ds.phase[rows])),
    ]


def log_ribbon(rec: rr.RecordingStream, ds: CuratedDataset) -> None:
    """Per group: alpha_a[b] and alpha_a[b] +- MAD[b] per action dimension, alpha_s, beta_a and beta_s."""
    d_a = ds.raw_action.shape[1]
    d_x = ds.state.shape[1] if ds.state is not None else 0
    for group, rib in ribbon_groups(ds).items():
        alpha_a = ribbon_matrix(rib["alpha_a"], d_a)
        mad = rib["mad"].to_numpy(np.float64)
        keep = np.isfinite(alpha_a).all(axis=1) & (rib["count"].to_numpy() > 0)
        if not keep.any():
            continue
        centre = 0.5 * (rib["phase_lo"].to_numpy(np.float64) + rib["phase_hi"].to_numpy(np.float64))
        index = [rr.TimeColumn("phase", sequence=phase_ticks(centre[keep]))]
        band = np.nan_to_num(mad[keep])
        for j, dim in enumerate(ds.action_names):
            for kind, values, colour, width in (
                ("median", alpha_a[keep, j], P.MEDIAN, 2.5),
                ("upper", alpha_a[keep, j] + band, P.BAND, 1.0),
                ("lower", alpha_a[keep, j] - band, P.BAND, 1.0),
            ):
                path = P.ribbon_action(group, dim, kind)
                _series_style(rec, path, colour, f"ribbon {kind} {dim}", width)
                _send_scalars(rec, path, index, values)
        if d_x and "alpha_s" in rib:
            alpha_s = ribbon_matrix(rib["alpha_s"], d_x)
            for j, dim in enumerate(ds.state_names):
                path = P.ribbon_state(group, dim)
                _series_style(rec, path, P.MEDIAN, f"ribbon median {dim}", 2.5)
                ok = keep & np.isfinite(alpha_s[:, j])
                _send_scalars(
                    rec, path, [rr.TimeColumn("phase", sequence=phase_ticks(centre[ok]))], alpha_s[ok, j]
                )
        for name in ("beta_a", "beta_s"):
            if name not in rib:
                continue
            values = rib[name].to_numpy(np.float64)
            ok = keep & np.isfinite(values)
            path = P.ribbon_magnitude(group, name)
            _series_style(rec, path, P.MEDIAN if name == "beta_a" else P.REPAIRED, name, 2.0)
            _send_scalars(rec, path, [rr.TimeColumn("phase", sequence=phase_ticks(centre[ok]))], values[ok])


def log_episode(rec: rr.RecordingStream, ds: CuratedDataset, episode: int, threshold: float) -> None:
    """Raw action, repaired target, trust (and state) of one episode; frames with w < threshold in red."""
    rows = np.flatnonzero(ds.episode == episode)
    low = rows[ds.weight[rows] < threshold]
    indexes, low_indexes = _episode_indexes(ds, rows), _episode_indexes(ds, low)
    for j, dim in enumerate(ds.action_names):
        for kind, values, colour in (("raw", ds.raw_action, P.RAW), ("repaired", ds.target, P.REPAIRED)):
            path = P.episode_action(episode, dim, kind)
            _series_style(rec, path, colour, f"{kind} {dim}")
            _send_scalars(rec, path, indexes, values[rows, j])
        if len(low):
            path = P.episode_action(episode, dim, "downweighted")
            _points_style(rec, path, f"w < {threshold:g}")
            _send_scalars(rec, path, low_indexes, ds.raw_action[low, j])
    if ds.state is not None:
        for j, dim in enumerate(ds.state_names):
            path = P.episode_state(episode, dim)
            _series_style(rec, path, P.RAW, f"state {dim}")
            _send_scalars(rec, path, indexes, ds.state[rows, j])
    path = P.episode_weight(episode, "value")
    _series_style(rec, path, P.WEIGHT, "trust w", 2.0)
    _send_scalars(rec, path, indexes, ds.weight[rows])
    if len(low):
        path = P.episode_weight(episode, "downweighted")
        _points_style(rec, path, f"w < {threshold:g}")
        _send_scalars(rec, path, low_indexes, ds.weight[low])
    if ds.corrupted is not None and ds.corrupted[rows].any():
        bad = rows[ds.corrupted[rows]]
        path = P.episode_weight(episode, "ground_truth")
        _points_style(rec, path, "ground truth: corrupted", P.TRUTH, "cross")
        _send_scalars(rec, path, _episode_indexes(ds, bad), np.zeros(len(bad)))
    ends = rows[[0, -1]]
    path = P.episode_weight(episode, "threshold")
    _series_style(rec, path, P.THRESHOLD, f"threshold {threshold:g}", 1.0)
    _send_scalars(rec, path, _episode_indexes(ds, ends), np.full(2, threshold))


def log_space(rec: rr.RecordingStream, ds: CuratedDataset, threshold: float) -> bool:
    """Paths in space coloured by trust, the current position, and the ribbon's median path alpha_s.

    Returns False (nothing logged) when neither the state nor the action is a 2-D/3-D position.
    """
    found = position_values(ds)
    if found is None:
        return False
    source, dims, values = found
    strips, points = (rr.LineStrips2D, rr.Points2D) if len(dims) == 2 else (rr.LineStrips3D, rr.Points3D)
    for episode in ds.episodes:
        rows = np.flatnonzero(ds.episode == episode)
        pos = values[rows][:, dims]
        colours = P.trust_colours(ds.weight[rows], threshold)
        if len(rows) > 1:
            segments = np.stack([pos[:-1], pos[1:]], axis=1)
            rec.log(
                P.space_path(int(episode)),
                strips(segments, colors=colours[:-1], radii=[P.PATH_RADIUS]),
                static=True,
            )
        rec.send_columns(
            P.space_position(int(episode)),
            indexes=_episode_indexes(ds, rows),
            columns=points.columns(positions=pos, colors=colours, radii=np.full(len(rows), P.POINT_RADIUS)),
        )
    if source == "state":
        for group, rib in ribbon_groups(ds).items():
            alpha_s = ribbon_matrix(rib["alpha_s"], values.shape[1])[:, dims]
            alpha_s = alpha_s[np.isfinite(alpha_s).all(axis=1)]
            if len(alpha_s) > 1:
                rec.log(
                    P.space_ribbon(group),
                    strips([alpha_s], colors=[P.MEDIAN], radii=[P.RIBBON_RADIUS]),
                    static=True,
                )
    return True


def worst_first(ds: CuratedDataset, threshold: float) -> list[int]:
    """Episodes ordered worst first: highest fraction down-weighted, then lowest mean trust."""
    return worst_episodes(ds, threshold)


def _nearest(pts: np.ndarray, target: np.ndarray) -> np.ndarray:
    """For each target, the closest of the sorted presentation timestamps ``pts``."""
    right = np.clip(np.searchsorted(pts, target), 1, len(pts) - 1) if len(pts) > 1 else np.zeros_like(target)
    left = np.maximum(right - 1, 0)
    pick = np.where(np.abs(pts[left] - target) <= np.abs(pts[right] - target), left, right)
    return pts[pick]


def _video_frame_times(
    ds: CuratedDataset, rows: np.ndarray, video: EpisodeVideo, pts: np.ndarray | None
) -> tuple[np.ndarray, int]:
    """Nanoseconds into the file of each frame: episode start + the frame's timestamp, snapped to a frame.

    Returns ``(nanos, off)``: ``off`` counts the frames more than half a frame period from every frame of the
    file (e.g. past its end), which the viewer then shows as the nearest frame.
    """
    target = np.round((video.from_timestamp + ds.timestamp[rows]) * 1e9).astype(np.int64)
    if pts is None or not len(pts):
        return target, 0
    snapped = _nearest(pts, target)
    half_frame = 0.5e9 / max(ds.fps, 1e-9)
    return snapped, int((np.abs(snapped - target) > half_frame).sum())


def log_cameras(rec: rr.RecordingStream, ds: CuratedDataset) -> list[str]:
    """Each episode's camera frames beside its trust: the video files once (static ``AssetVideo``), then one
    ``VideoFrameReference`` per frame on all three time lines. Returns one-line notes (frames off the video).

    Only the files that hold a logged episode are embedded in the recording.
    """
    notes: list[str] = []
    assets: dict[Path, tuple[str, np.ndarray | None]] = {}
    for key, per_episode in ds.videos.items():
        for episode in ds.episodes:
            video = per_episode.get(int(episode))
            if video is None:
                continue
            if video.path not in assets:
                entity = P.video_asset(video.path.relative_to(ds.root).as_posix())
                asset = rr.AssetVideo(path=video.path)
                rec.log(entity, asset, static=True)
                try:
                    pts: np.ndarray | None = np.sort(asset.read_frame_timestamps_nanos())
                except Exception as err:  # an mp4 Rerun cannot parse: reference by time, unsnapped
                    reason = (str(err).splitlines() or [type(err).__name__])[0]
                    notes.append(
                        f"camera {key}: could not read the frame times of {video.path.name} ({reason})"
                    )
                    pts = None
                assets[video.path] = (entity, pts)
            entity, pts = assets[video.path]
            rows = np.flatnonzero(ds.episode == episode)
            nanos, off = _video_frame_times(ds, rows, video, pts)
            if off:
                notes.append(
                    f"camera {key}: {off} frame(s) of episode {int(episode)} fall outside "
                    f"{video.path.name}; they show its nearest frame"
                )
            rec.send_columns(
                P.episode_camera(int(episode), key),
                indexes=_episode_indexes(ds, rows),
                columns=rr.VideoFrameReference.columns(timestamp=nanos, video_reference=[entity] * len(rows)),
            )
    return notes


def cameras_of(ds: CuratedDataset, episode: int) -> list[str]:
    """The video features with frames of ``episode`` (in the order of meta/info.json)."""
    return [key for key, per_episode in ds.videos.items() if episode in per_episode]


def log_summary(rec: rr.RecordingStream, ds: CuratedDataset, threshold: float) -> None:
    """Bar charts of mean trust and fraction down-weighted per episode, and a text table, worst first."""
    summary = episode_summary(ds, threshold)
    episodes = summary["episode"].to_numpy(np.float64)
    if len(episodes) > 1:  # Rerun refuses a bar chart of a single value; the table below still has it
        for path, column, colour in (
            (P.SUMMARY_MEAN_WEIGHT, "mean_weight", P.WEIGHT),
            (P.SUMMARY_FRACTION_DOWN, "fraction_downweighted", P.DOWN),
        ):
            values = summary[column].to_numpy(np.float64)
            rec.log(path, rr.BarChart(values, abscissa=episodes, color=colour), static=True)
    worst = summary.set_index("episode").loc[worst_first(ds, threshold)].reset_index()
    lines = [
        f"# Episodes, worst first (w < {threshold:g} is down-weighted)",
        "",
        "| episode | frames | mean w | down-weighted | segments |",
        "|---:|---:|---:|---:|---:|",
    ]
    for row in worst.head(50).itertuples():
        lines.append(
            f"| {row.episode} | {row.frames} | {row.mean_weight:.3f} | {row.fraction_downweighted:.1%} "
            f"| {row.segments} |"
        )
    segments = downweighted_segments(ds, threshold).head(20)
    if len(segments):
        lines += [
            "",
            "## Worst segments",
            "",
            "| episode | frames | phase | mean w |",
            "|---:|---:|---:|---:|",
        ]
        for seg in segments.itertuples():
            lines.append(
                f"| {seg.episode} | {seg.start_frame}-{seg.end_frame} "
                f"| {seg.phase_lo:.2f}-{seg.phase_hi:.2f} "
                f"| {seg.mean_weight:.3f} |"
            )
    quality = phase_quality(ds.curation)
    if quality:
        lines += ["", "## Phase quality", ""]
        for group in quality:
            lines.append(f"* {group.line()}")
            if group.warning:
                lines.append(f"  * {group.warning}")
    rec.log(P.SUMMARY_TEXT, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)


def _stack(views: list) -> rrb.Vertical | rrb.Grid:
    """Views one under the other, or in a grid when there are many (high-dimensional actions)."""
    return rrb.Vertical(*views) if len(views) <= 4 else rrb.Grid(*views, grid_columns=2)


def build_blueprint(ds: CuratedDataset, threshold: float, *, active_tab: int = 0) -> rrb.Blueprint:
    """Overview tab (ribbon, paths, summary), then one tab per episode (MAX_EPISODE_TABS, worst first).

    ``active_tab``: which tab is shown first (0: overview, k: the k-th worst episode).
    """
    worst = worst_first(ds, threshold)
    found = position_dims(ds)
    has_space, space_dim = found is not None, (len(found[1]) if found else 2)
    groups = list(ribbon_groups(ds))
    group_of = episode_groups(ds, groups)
    space_view = rrb.Spatial2DView if space_dim == 2 else rrb.Spatial3DView
    ribbon_views = []
    for g in groups:
        name = P.group_name(g)
        for dim in ds.action_names:
            origin = f"ribbon/{name}/action/{dim}"
            ribbon_views.append(rrb.TimeSeriesView(origin=origin, name=f"ribbon {name}: action {dim}"))
        ribbon_views.append(
            rrb.TimeSeriesView(origin=f"ribbon/{name}/magnitude", name=f"ribbon {name}: magnitudes")
        )
    side = [
        rrb.BarChartView(origin=P.SUMMARY_MEAN_WEIGHT, name="mean trust per episode"),
        rrb.BarChartView(origin=P.SUMMARY_FRACTION_DOWN, name="fraction down-weighted per episode"),
        rrb.TextDocumentView(origin=P.SUMMARY_TEXT, name="worst episodes"),
    ]
    if has_space:
        side.insert(0, space_view(origin="space", name="paths (red: w < threshold)"))
    overview = [_stack(ribbon_views)] if ribbon_views else []
    shares = [3, 2, 2, 2] if has_space else None
    tabs: list[rrb.Container] = [
        rrb.Horizontal(*overview, rrb.Vertical(*side, row_shares=shares), name="overview")
    ]
    for episode in worst[:MAX_EPISODE_TABS]:
        group = P.group_name(group_of.get(episode, -1))
        plots = [
            rrb.TimeSeriesView(
                origin=f"episodes/{episode}/action/{dim}",
                contents=[f"episodes/{episode}/action/{dim}/**", f"ribbon/{group}/action/{dim}/**"],
                name=f"episode {episode}: action {dim}",
            )
            for dim in ds.action_names
        ]
        weight = rrb.TimeSeriesView(origin=f"episodes/{episode}/weight", name=f"episode {episode}: trust w")
        cameras = [
            rrb.Spatial2DView(origin=P.episode_camera(episode, key), name=f"episode {episode}: {key}")
            for key in cameras_of(ds, episode)
        ]
        if not cameras:
            plots.append(weight)
        content: list[rrb.Container | rrb.View] = [_stack(plots)]
        if has_space:
            content.append(
                space_view(
                    origin="space",
                    contents=[f"space/episodes/{episode}/**", f"space/ribbon/{group}"],
                    name=f"path of episode {episode}",
                )
            )
        tab: rrb.Container
        if cameras:  # the frames next to the trust, above the actions
            top = rrb.Horizontal(*cameras, weight, column_shares=[1] * len(cameras) + [2])
            tab = rrb.Vertical(top, rrb.Horizontal(*content), row_shares=[2, 3], name=f"episode {episode}")
        else:
            tab = rrb.Horizontal(*content, name=f"episode {episode}")
        tabs.append(tab)
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=min(active_tab, len(tabs) - 1)),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="phase", state="collapsed"),
    )


def log_dataset(rec: rr.RecordingStream, ds: CuratedDataset, threshold: float) -> list[str]:
    """Log everything about ``ds`` to ``rec`` (see docs/inspect.md for what goes where); returns notes."""
    log_ribbon(rec, ds)
    for episode in ds.episodes:
        log_episode(rec, ds, int(episode), threshold)
    notes = log_cameras(rec, ds)
    log_space(rec, ds, threshold)
    log_summary(rec, ds, threshold)
    return notes


def display_available() -> bool:
    """True where a native viewer window can open (macOS, Windows, or an X11/Wayland display)."""
    return sys.platform in ("darwin", "win32") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


def default_rrd_path(dataset_root: Path) -> Path:
    """``./<dataset name>.inspect.rrd`` in the working directory (the dataset itself is left untouched)."""
    return Path.cwd() / f"{Path(dataset_root).resolve().name}.inspect.rrd"


def log_curation(
    dataset_root: Path,
    *,
    episodes: list[int] | None = None,
    save: Path | None = None,
    spawn: bool = False,
    web: bool = False,
    threshold: float = DEFAULT_THRESHOLD,
    serve_seconds: float | None = None,
    video: bool = True,
) -> Path | None:
    """Log a curated dataset to Rerun; returns the .rrd written, or None when a viewer got the data.

    ``save`` writes that file. Otherwise ``web`` serves the web viewer on localhost (blocking until Ctrl-C,
    or ``serve_seconds``), ``spawn`` opens the native viewer when a display exists; in every other case
    (headless) the recording goes to :func:`default_rrd_path`, to be opened with ``rerun FILE.rrd``.
    ``video=False`` leaves the camera frames out (a smaller recording); a camera whose files are missing is
    left out with a one-line note on stderr.
    """
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be in [0, 1], got {threshold}: pass e.g. --threshold 0.5")
    ds = load_curated(dataset_root).select(episodes)
    if not video:
        ds = dataclasses.replace(ds, videos={})
    for note in ds.notes:
        typer.echo(f"note: {note}", err=True)
    rec = rr.RecordingStream(
        APPLICATION_ID, recording_id=f"pacer-inspect-{Path(dataset_root).resolve().name}"
    )
    blueprint = build_blueprint(ds, threshold)
    if save is None and web:
        _serve_web(rec, ds, threshold, blueprint, serve_seconds)
        return None
    if save is None and spawn and display_available():
        try:
            rec.spawn(default_blueprint=blueprint)
        except Exception as err:  # no viewer binary, no GPU...: fall back to a file
            typer.echo(f"could not start the Rerun viewer ({err}); writing a file instead", err=True)
        else:
            _echo_notes(log_dataset(rec, ds, threshold))
            rec.flush()
            return None
    target = Path(save) if save is not None else default_rrd_path(Path(dataset_root))
    if target.suffix != ".rrd":
        raise ValueError(f"--save {target}: the file must end in .rrd (e.g. --save inspect.rrd)")
    target.parent.mkdir(parents=True, exist_ok=True)
    rec.save(target, default_blueprint=blueprint)
    _echo_notes(log_dataset(rec, ds, threshold))
    rec.flush()
    rec.disconnect()
    typer.echo(f"wrote {target}; open it with: rerun {target}")
    return target


def _echo_notes(notes: list[str]) -> None:
    for note in notes:
        typer.echo(f"note: {note}", err=True)


def _serve_web(
    rec: rr.RecordingStream,
    ds: CuratedDataset,
    threshold: float,
    blueprint: rrb.Blueprint,
    serve_seconds: float | None,
) -> None:
    """Serve the recording over gRPC and the web viewer on localhost until Ctrl-C (or ``serve_seconds``)."""
    uri = rec.serve_grpc(default_blueprint=blueprint)
    _echo_notes(log_dataset(rec, ds, threshold))
    rr.serve_web_viewer(connect_to=uri, open_browser=False)
    typer.echo(f"serving the web viewer on http://localhost:9090/?url={uri}; Ctrl-C stops it")
    deadline = time.monotonic() + serve_seconds if serve_seconds is not None else None
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    rec.disconnect()


app = typer.Typer(add_completion=False, help="Inspect a curated dataset in the Rerun viewer.")


@app.command()
def inspect(
    dataset: Annotated[Path, typer.Argument(help="The curated dataset (OUT of `pacer-curate IN OUT`).")],
    episode: Annotated[
        list[int] | None, typer.Option("--episode", "-e", help="Episode to log (repeatable; default: all).")
    ] = None,
    save: Annotated[
        Path | None, typer.Option(help="Write the recording to this .rrd instead of a viewer.")
    ] = None,
    web: Annotated[bool, typer.Option("--web", help="Serve the web viewer on localhost.")] = False,
    threshold: Annotated[float, typer.Option(help="Frames with trust w below this are drawn red.")] = (
        DEFAULT_THRESHOLD
    ),
    video: Annotated[
        bool, typer.Option("--video/--no-video", help="Show each episode's camera frames (video features).")
    ] = True,
) -> None:
    """Log ribbon, trust weights and repaired targets of DATASET to Rerun (headless: write an .rrd)."""
    try:
        log_curation(
            dataset,
            episodes=episode or None,
            save=save,
            spawn=True,
            web=web,
            threshold=threshold,
            video=video,
        )
    except ValueError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from None
