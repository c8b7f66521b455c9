"""PACER curation on a Ray cluster: the exact leave-one-out statistics of Sec. 3.4 in parallel tasks.

How the work divides (docs/performance.md, "Beyond one machine"):

* **Phase** (Sec. 3.2) is fitted on the driver, once per task (group), on all of the group's states, with
  the same seed as the local engine, so the phases are the same numbers; the per-frame phase and bin are
  then known everywhere.
* **Trust** (Sec. 3.4) is the only stage whose cost grows faster than the frame count (each demo's
  anchor, and the spread of the other demos' residuals around it, are statistics of the *other* demos of
  the bin). Tasks and bins are independent, but a bin's values must meet in one place for exact medians, so
  the unit of work is a block of whole (task, bin) cells: frames are grouped by bin, contiguous bins are cut
  into blocks of about equal frame counts (a few per cluster CPU), and each block runs
  :func:`pacer_curate.trust.loo_statistics` in one Ray task. The results are scattered back by frame.
* **Ribbon and repair** (Sec. 3.3, 3.5) are per-bin medians and per-frame maps, linear in the frames; they
  run on the driver in the local engine's own code, so everything but the LOO statistics is *the same
  code* as :func:`pacer_curate.pipeline.curate`, and the results are the same floats.

:func:`curate_ray` takes the arguments and gives the result of :func:`pacer_curate.pipeline.curate`, plus
``address`` (``None``: the running Ray session, or a new local one; ``"auto"`` or ``"ray://head:10001"``: a
cluster) and ``blocks``.
``python -m pacer_curate.ray_engine IN OUT --address auto`` curates a LeRobot dataset (a local folder or
a pyarrow-filesystem URI such as ``s3://bucket/dataset``) and is what ``ray job submit`` runs.
Distributing by Ray is not in the paper.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from pacer_curate.config import CurationConfig
from pacer_curate.trust import LooStats, loo_statistics

BLOCKS_PER_CPU = 4
"""(not in the paper) Blocks of whole bins per cluster CPU: enough to balance uneven bins."""


def _ray():
    try:
        import ray
    except ImportError as err:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "the Ray engine needs Ray: pip install 'pacer-curate[ray]' (or pip install 'ray[data]')"
        ) from err
    return ray


def connect(address: str | None = None) -> None:
    """Join the running Ray session, or start one: ``None`` local, ``"auto"`` / ``"ray://..."`` a cluster."""
    ray = _ray()
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)


def bin_blocks(bin_index: np.ndarray, bins: int, n_blocks: int) -> list[np.ndarray]:
    """Frame indices of ``n_blocks`` (or fewer) blocks of whole, contiguous bins with about equal frames."""
    count = np.bincount(bin_index, minlength=bins)
    order = np.argsort(bin_index, kind="stable")
    edges = np.r_[0, np.cumsum(count)]
    n_blocks = max(1, min(n_blocks, int(np.count_nonzero(count))))
    # cut after the bin whose cumulative frame count first reaches each k/n_blocks share
    cuts = np.searchsorted(edges[1:], np.arange(1, n_blocks) * edges[-1] / n_blocks, side="left") + 1
    bounds = np.unique(np.r_[0, cuts, bins])
    blocks = [order[edges[lo] : edges[hi]] for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    return [b for b in blocks if b.size]


def _block_stats(action: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int) -> LooStats:
    return loo_statistics(action, bin_index, episode, bins)


_REMOTE: list = []


def _remote_block_stats():
    if not _REMOTE:
        _REMOTE.append(_ray().remote(_block_stats))
    return _REMOTE[0]


def ray_loo_statistics(
    action: np.ndarray,
    bin_index: np.ndarray,
    episode: np.ndarray,
    bins: int,
    *,
    blocks: int | None = None,
) -> LooStats:
    """:func:`pacer_curate.trust.loo_statistics` with blocks of whole bins in parallel Ray tasks (exact).

    Every statistic of a bin uses only that bin's frames, so splitting between bins changes no value.
    ``blocks``: number of tasks (default ``BLOCKS_PER_CPU`` x the cluster's CPUs).
    """
    ray = _ray()
    connect()
    if blocks is None:
        blocks = BLOCKS_PER_CPU * max(1, int(ray.cluster_resources().get("CPU", 1)))
    remote = _remote_block_stats()
    parts = bin_blocks(bin_index, bins, blocks)
    futures = [remote.remote(action[rows], bin_index[rows], episode[rows], bins) for rows in parts]
    stats = LooStats.empty(*action.shape)
    for rows, part in zip(parts, ray.get(futures), strict=True):
        stats.anchor[rows] = part.anchor
        stats.median_residual[rows] = part.median_residual
        stats.mad[rows] = part.mad
        stats.support[rows] = part.support
    return stats


def curate_ray(*args: Any, address: str | None = None, blocks: int | None = None, **kwargs: Any):
    """:func:`pacer_curate.pipeline.curate` with the LOO statistics on Ray; same arguments, same result.

    Args:
        args, kwargs: the arguments of ``curate`` (state, action, episode_index, config, group=,
            frame_index=, progress=), passed on unchanged.
        address: Ray cluster to use (``None``: the running session or a new local one; ``"auto"``: the
            cluster this process runs in, e.g. under ``ray job submit``; ``"ray://head:10001"``: Ray client).
        blocks: number of LOO tasks per group (default ``BLOCKS_PER_CPU`` x cluster CPUs).

    Returns:
        The :class:`pacer_curate.pipeline.CurationResult` of the local engine: the phase, ribbon and repair
        run on the driver in the local engine's code, the LOO statistics in Ray tasks (exact), so weights
        and targets are the same floats. The aligned consensus stays in the driver process (``jobs=1``
        unless given: forking a Ray driver, with its gRPC threads, is not safe).
    """
    from pacer_curate import pipeline

    connect(address)
    if kwargs.get("jobs") is None:
        kwargs["jobs"] = 1

    def stats_fn(a: np.ndarray, b: np.ndarray, e: np.ndarray, n: int) -> LooStats:
        return ray_loo_statistics(a, b, e, n, blocks=blocks)

    return pipeline.curate(*args, loo_statistics=stats_fn, **kwargs)


# -------------------------------------------------------------------------- datasets anywhere pyarrow reads


def _is_uri(spec: str) -> bool:
    return "://" in spec and not spec.startswith("file://")


def stage_in(uri: str, local: Path) -> Path:
    """Copy a LeRobot dataset from a pyarrow filesystem URI (``s3://``, ``gs://``...) to ``local``."""
    from pyarrow import fs

    source, path = fs.FileSystem.from_uri(uri)
    fs.copy_files(path, str(local), source_filesystem=source, destination_filesystem=fs.LocalFileSystem())
    return local


def stage_out(local: Path, uri: str) -> None:
    """Upload a curated dataset folder to a pyarrow filesystem URI."""
    from pyarrow import fs

    target, path = fs.FileSystem.from_uri(uri)
    fs.copy_files(str(local), path, source_filesystem=fs.LocalFileSystem(), destination_filesystem=target)


def curate_dataset_ray(input: str, output: str, config: CurationConfig | None = None, *, address=None, **kw):
    """:func:`pacer_curate.curate_dataset` with the LOO statistics on Ray; IN/OUT may be pyarrow URIs.

    A URI input is staged to a local temporary folder first (the tabular files and any videos), a URI
    output is written locally and uploaded at the end. Returns the run record (``curation.json``).
    """
    from pacer_curate.curation import curate_dataset

    with tempfile.TemporaryDirectory(prefix="pacer-ray-") as tmp:
        src = stage_in(input, Path(tmp) / "in") if _is_uri(input) else Path(input.removeprefix("file://"))
        out = Path(tmp) / "out" if _is_uri(output) else Path(output.removeprefix("file://"))
        report = curate_dataset(src, out, config, engine="ray", address=address, **kw)
        if _is_uri(output):
            stage_out(out, output)
    return getattr(report, "record", report)


def main(argv: list[str] | None = None) -> None:
    """``python -m pacer_curate.ray_engine IN OUT [--address auto]``: what ``ray job submit`` runs."""
    parser = argparse.ArgumentParser(prog="python -m pacer_curate.ray_engine", description=main.__doc__)
    parser.add_argument("input", help="LeRobot dataset folder or pyarrow URI (s3://bucket/path ...)")
    parser.add_argument("output", help="output folder or pyarrow URI")
    parser.add_argument("--address", default=None, help="Ray address (auto under `ray job submit`)")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    record = curate_dataset_ray(args.input, args.output, address=args.address, overwrite=args.overwrite)
    summary = record["summary"]
    print(
        f"curated {summary['frames']} frames of {summary['episodes']} episodes on Ray: mean trust "
        f"{summary['mean_weight']:.3f}, {summary['frac_low_weight']:.1%} of frames below "
        f"{summary['low_weight_threshold']}"
    )


if __name__ == "__main__":
    main()
