"""The static report of `pacer-curate report`."""

from __future__ import annotations

import base64
import io
import re

import matplotlib.image as mpimg
import pytest
from _viz_utils import write_curated_fixture
from typer.testing import CliRunner

from pacer_curate.viz.data import load_curated
from pacer_curate.viz.report import app, write_report
from pacer_curate.viz.summary import downweighted_segments, episode_summary, weight_heatmap


@pytest.fixture(scope="module")
def curated(tmp_path_factory: pytest.TempPathFactory):
    return write_curated_fixture(tmp_path_factory.mktemp("report") / "curated")


@pytest.fixture(scope="module")
def html_report(curated, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("html") / "report.html"
    result = CliRunner().invoke(app, [str(curated.root), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out.read_text()


def _figures(page: str) -> dict[str, bytes]:
    found = re.findall(r'<figure id="([a-z_]+)"><img [^>]*src="data:image/png;base64,([^"]+)"', page)
    return {name: base64.b64decode(data) for name, data in found}


def test_html_report_embeds_every_expected_figure_as_png(html_report):
    figures = _figures(html_report)
    assert list(figures) == ["ribbon", "heatmap", "summary", "worst_segments", "paths"]
    for png in figures.values():
        image = mpimg.imread(io.BytesIO(png), format="png")
        assert image.shape[0] > 100 and image.shape[1] > 300
    assert 'src="http' not in html_report  # self-contained


def test_html_report_lists_the_worst_segments_of_the_dataset(curated, html_report):
    page = html_report
    segments = downweighted_segments(load_curated(curated.root))
    assert len(segments) == 2  # the fixture perturbs episodes 0 and 2
    table = page.split('id="worst_segments_table"')[1]
    for seg in segments.itertuples():
        assert f"<td>{seg.episode}</td><td>{seg.start_frame}</td><td>{seg.end_frame}</td>" in table


def test_png_report_stacks_the_figures_in_one_image(curated, tmp_path):
    out = tmp_path / "report.png"
    drawn = write_report(curated.root, out)
    assert drawn == ["ribbon", "heatmap", "summary", "worst_segments", "paths"]
    image = mpimg.imread(out)
    assert image.shape[0] > image.shape[1] > 500  # tall: one panel under the other


def test_report_without_spatial_state_has_no_path_figure(tmp_path):
    fx = write_curated_fixture(tmp_path / "joints", spatial=False, lengths=(30, 35))
    out = tmp_path / "report.html"
    assert write_report(fx.root, out) == ["ribbon", "heatmap", "summary", "worst_segments"]
    assert list(_figures(out.read_text())) == ["ribbon", "heatmap", "summary", "worst_segments"]


def test_report_without_downweighted_frames_still_draws(tmp_path):
    fx = write_curated_fixture(tmp_path / "clean", lengths=(30, 30))
    out = tmp_path / "report.html"
    assert "worst_segments" in write_report(fx.root, out, threshold=0.0)
    table = out.read_text().split('id="worst_segments_table"')[1]
    assert "<th>start_frame</th>" in table and "<td>" not in table  # header only: no segment


def test_heatmap_and_summary_agree_with_the_frames(curated):
    ds = load_curated(curated.root)
    episodes, matrix = weight_heatmap(ds, bins=4)
    assert matrix.shape == (3, 4)
    summary = episode_summary(ds)
    frames = curated.frames
    for ep in episodes:
        w = frames.loc[frames["episode_index"] == ep, "pacer.weight"]
        assert summary.loc[ep, "mean_weight"] == pytest.approx(w.mean(), rel=1e-6)
        assert summary.loc[ep, "fraction_downweighted"] == pytest.approx((w < 0.5).mean())


@pytest.mark.parametrize(("name", "message"), [("report.pdf", "must end in .html or .png")])
def test_report_bad_output_is_a_one_line_error(curated, tmp_path, name, message):
    result = CliRunner().invoke(app, [str(curated.root), "--out", str(tmp_path / name)])
    assert result.exit_code == 2
    assert message in result.output
