"""`pacer-curate report --out r.html` is a web page: render it in a real browser (headless Chromium).

The DOM Chromium builds must hold the summary, the ribbon, the per-episode trust and the down-weighted
segments (section ids and headings), every embedded figure must decode in the browser (a probe script records
each image's natural size), and the screenshot must be a PNG of the window's size with real content in it.
Skipped where Chromium is absent (Debian: ``apt-get install chromium``; CI installs it in .ci/run).
"""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from _viz_utils import write_curated_fixture
from PIL import Image

from pacer_curate.viz import paths as P
from pacer_curate.viz.data import load_curated
from pacer_curate.viz.report import write_report
from pacer_curate.viz.summary import downweighted_segments

CHROMIUM = next(
    (found for name in ("chromium", "chromium-browser", "google-chrome") if (found := shutil.which(name))),
    None,
)
pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no Chromium on PATH (Debian: apt-get install chromium): the page is not rendered",
)
WIDTH, HEIGHT = 1400, 2400
PROBE = """<script>
window.addEventListener("load", () => {
  document.body.dataset.decoded = [...document.images]
    .filter((img) => img.complete && img.naturalWidth > 0)
    .map((img) => `${img.closest("figure").id}:${img.naturalWidth}x${img.naturalHeight}`)
    .join(" ");
});
</script>"""
"""Appended to a copy of the page: after load, <body data-decoded> lists the images the browser decoded."""
QUALITY = {
    "phase_quality": {
        "0": {
            "verdict": "non-monotone",
            "kendall_tau": {"0": 0.95, "1": 0.31, "2": 0.72},
            "warning": "fix it",
        }
    }
}


def chromium(*args: str, profile: Path) -> str:
    """Run headless Chromium on ``args``; returns its stdout (a crash or a hang fails the test)."""
    assert CHROMIUM is not None
    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",  # CI runs as root
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=10000",  # let the page finish loading (and the probe run) before dumping
        *args,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=240, check=False)
    assert done.returncode == 0, f"chromium failed ({done.returncode}): {done.stderr[-2000:]}"
    return done.stdout


class _Dom(HTMLParser):
    """Element ids, h2/h3 headings (text), table cells after each id, and the <body> attributes."""

    def __init__(self) -> None:
        super().__init__()
        self.ids: list[str] = []
        self.headings: dict[str, list[str]] = {"h2": [], "h3": []}
        self.body: dict[str, str | None] = {}
        self.images: list[str] = []
        self._heading: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        if values.get("id"):
            self.ids.append(str(values["id"]))
        if tag == "body":
            self.body = values
        if tag == "img":
            self.images.append(str(values.get("src") or ""))
        if tag in self.headings:
            self._heading = tag
            self.headings[tag].append("")

    def handle_endtag(self, tag: str) -> None:
        if tag == self._heading:
            self._heading = None

    def handle_data(self, data: str) -> None:
        if self._heading:
            self.headings[self._heading][-1] += data


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory):
    """The fixture's report, its DOM as Chromium built it, and a screenshot of the first WIDTH x HEIGHT."""
    root = tmp_path_factory.mktemp("browser")
    fx = write_curated_fixture(root / "curated", curation=QUALITY)
    page = root / "report.html"
    write_report(fx.root, page)
    probe = root / "probe.html"
    probe.write_text(page.read_text().replace("</body>", PROBE + "</body>"))
    dom_text = chromium("--dump-dom", probe.as_uri(), profile=root / "profile")
    shot = root / "report.png"
    chromium(
        f"--screenshot={shot}", f"--window-size={WIDTH},{HEIGHT}", page.as_uri(), profile=root / "profile"
    )
    dom = _Dom()
    dom.feed(dom_text)
    return fx, page.read_text(), dom_text, dom, shot


def test_the_page_has_the_summary_ribbon_trust_and_segments_sections(rendered):
    _, _, _, dom, _ = rendered
    for section in ("section-summary", "section-ribbon", "section-trust", "section-segments"):
        assert section in dom.ids
    assert dom.headings["h2"] == ["Summary", "Ribbon", "Per-episode trust", "Down-weighted segments", "Paths"]
    assert dom.headings["h3"] == ["Phase quality", "Worst episodes", "Worst segments"]
    order = [i for i in dom.ids if i in ("ribbon", "heatmap", "summary", "worst_segments", "paths")]
    assert order == ["ribbon", "heatmap", "summary", "worst_segments", "paths"]


def test_every_embedded_figure_decodes_in_the_browser(rendered):
    _, page, _, dom, _ = rendered
    expected = {}
    for name, data in re.findall(
        r'<figure id="([a-z_]+)"><img [^>]*src="data:image/png;base64,([^"]+)"', page
    ):
        width, height = Image.open(io.BytesIO(base64.b64decode(data))).size
        expected[name] = f"{width}x{height}"
    assert len(expected) == 5 and all(src.startswith("data:image/png;base64,") for src in dom.images)
    decoded = dict(item.split(":") for item in (dom.body.get("data-decoded") or "").split())
    assert decoded == expected  # the browser decoded every figure, at the size matplotlib drew it


def test_the_dom_holds_the_numbers_of_the_dataset(rendered):
    fx, _, dom_text, _, _ = rendered
    ds = load_curated(fx.root)
    assert f"{len(ds.episodes)} episodes, {len(ds.weight)} frames" in dom_text
    assert "task 0: verdict non-monotone" in dom_text and "lowest: episode 1 0.31" in dom_text
    segments = dom_text.split('id="worst_segments_table"')[1]
    for seg in downweighted_segments(ds).itertuples():
        assert f"<td>{seg.episode}</td><td>{seg.start_frame}</td><td>{seg.end_frame}</td>" in segments


def test_the_screenshot_is_a_full_size_page_with_the_figures_drawn(rendered):
    *_, shot = rendered
    image = Image.open(shot)
    assert image.format == "PNG" and image.size == (WIDTH, HEIGHT)
    pixels = np.asarray(image.convert("RGB")).reshape(-1, 3)
    colours = np.unique(pixels, axis=0)
    assert len(colours) > 200  # text alone gives a few grey levels; the figures give many colours
    background = (pixels == pixels[0]).all(axis=1).mean()
    assert background < 0.95  # not a blank page
    red = np.abs(pixels.astype(int) - np.array(P.DOWN)).max(axis=1) <= 12
    assert red.sum() > 50  # the red down-weighted points of the ribbon are on screen
