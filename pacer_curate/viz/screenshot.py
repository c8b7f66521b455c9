"""Screenshots of the real Rerun viewer, headless (for docs/inspect.md).

``python -m pacer_curate.viz.screenshot DATASET OUT_DIR`` starts ``rerun --headless`` (no window; it needs a
Vulkan adapter, e.g. Mesa's software ``lavapipe``: ``apt-get install mesa-vulkan-drivers``), logs DATASET as
``pacer-curate inspect`` would, and saves one PNG per tab: ``inspect_overview.png`` and
``inspect_episode.png`` (the worst episode).
"""

from __future__ import annotations

import shutil
import socket
import sys
import time
from pathlib import Path
from typing import Annotated

import rerun as rr
import typer
from rerun.experimental import ViewerClient

from pacer_curate.viz.data import load_curated
from pacer_curate.viz.inspect import APPLICATION_ID, build_blueprint, log_dataset
from pacer_curate.viz.summary import DEFAULT_THRESHOLD


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(path: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not (path.is_file() and path.stat().st_size > 0):
        if time.monotonic() > deadline:
            raise TimeoutError(f"the viewer wrote no screenshot to {path} within {timeout:.0f} s")
        time.sleep(0.5)
    time.sleep(1.0)  # let the writer finish


def take_screenshots(
    dataset: Path, out_dir: Path, *, threshold: float = DEFAULT_THRESHOLD, settle_s: float = 8.0
) -> list[Path]:
    """Log ``dataset`` into a headless viewer and save the overview and worst-episode tabs as PNGs."""
    executable = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    port = _free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    ds = load_curated(dataset)
    out_dir.mkdir(parents=True, exist_ok=True)
    viewer = ViewerClient.spawn(
        headless=True, port=port, hide_welcome_screen=True, executable_path=executable
    )
    written = []
    try:
        time.sleep(3.0)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"pacer-inspect-{Path(dataset).resolve().name}")
        rec.connect_grpc(url, default_blueprint=build_blueprint(ds, threshold))
        log_dataset(rec, ds, threshold)
        rec.flush()
        for tab, name in ((0, "inspect_overview.png"), (1, "inspect_episode.png")):
            rec.send_blueprint(build_blueprint(ds, threshold, active_tab=tab), make_active=True)
            rec.flush()
            time.sleep(settle_s)
            target = (out_dir / name).resolve()
            target.unlink(missing_ok=True)
            viewer.save_screenshot(str(target))
            _wait_for(target, timeout=120.0)
            written.append(target)
    finally:
        viewer.close()
    return written


def main(
    dataset: Annotated[Path, typer.Argument(help="A curated dataset.")],
    out_dir: Annotated[Path, typer.Argument(help="Folder for the PNGs.")] = Path("docs/img"),
) -> None:
    for path in take_screenshots(dataset, out_dir):
        typer.echo(f"wrote {path}")


if __name__ == "__main__":
    typer.run(main)
