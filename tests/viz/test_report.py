"""The static report of `pacer-curate report`."""

from __future__ import annotations

import base64
import io
import re

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import pandas as pd
import pytest
from _viz_utils import write_curated_fixture
from typer.testing import CliRunner

from pacer_curate.viz.data import load_curated
from pacer_curate.viz.report import app, choose, draw_ribbon, write_report
from pacer_curate.viz.summary import downweighted_segments, episode_summary, format_ranges, weight_heatmap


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


def _left_out(page: str) -> str:
    found = re.search(r'<ul id="left_out">(.*?)</ul>', page)
    return found.group(1) if found else ""


def _first_column(page: str, heading_id: str) -> list[int]:
    table = page.split(f'id="{heading_id}"')[1].split("</table>")[0]
    return [int(row) for row in re.findall(r"<tr><td>(-?\d+)</td>", table)]


def test_many_episodes_show_the_worst_thirty_and_name_the_rest(tmp_path):
    fx = write_curated_fixture(tmp_path / "many", lengths=(24,) * 34)
    frames = fx.frames
    weight = frames.groupby("episode_index")["pacer.weight"]
    table = pd.DataFrame({"down": weight.apply(lambda w: (w < 0.5).mean()), "mean": weight.mean()})
    worst = table.sort_values(["down", "mean"], ascending=[False, True]).index.tolist()
    out = tmp_path / "r.html"
    write_report(fx.root, out)
    page = out.read_text()
    note = _left_out(page)
    assert "Episodes: 30 of 34 shown" in note
    assert f"Left out: {format_ranges(worst[30:])}." in note
    assert "Action dimensions" not in note  # 2 dimensions: all shown
    assert _first_column(page, "worst_episodes") == worst[:20]
    assert set(_first_column(page, "worst_segments_table")) <= set(worst[:30])
    assert "34 episodes, 816 frames" in page  # the summary line counts the whole dataset


def test_episodes_option_chooses_the_episodes_drawn(curated, tmp_path):
    out = tmp_path / "r.html"
    result = CliRunner().invoke(app, [str(curated.root), "--out", str(out), "--episodes", "1-2"])
    assert result.exit_code == 0, result.output
    page = out.read_text()
    assert "Episodes: 2 of 3 shown (1-2), chosen with --episodes. Left out: 0." in _left_out(page)
    assert sorted(_first_column(page, "worst_episodes")) == [1, 2]
    assert set(_first_column(page, "worst_segments_table")) == {2}  # episode 0's segment is left out
    assert "Episodes: 2 of 3 shown" in result.output


def test_dims_option_draws_only_the_chosen_dimensions(curated, tmp_path):
    out = tmp_path / "r.html"
    result = CliRunner().invoke(app, [str(curated.root), "--out", str(out), "--dims", "vy"])
    assert result.exit_code == 0, result.output
    assert "Action dimensions: 1 of 2 shown (vy), chosen with --dims. Left out: 0." in _left_out(
        out.read_text()
    )
    fig = plt.figure()
    draw_ribbon(fig, load_curated(curated.root), 0.5, dims=[1])
    titles = [ax.get_title() for ax in fig.axes if ax.axison]
    plt.close(fig)
    assert titles == ["action vy", "median magnitudes"]


def test_many_dimensions_show_the_six_most_varying_by_default():
    from pacer_curate.viz.bench import synthetic_curation

    ds = synthetic_curation(episodes=3, frames=20, d_a=10)
    ds.raw_action[:, [0, 2, 5, 7, 8, 9]] *= 10.0
    chosen = choose(ds, 0.5)
    assert chosen.dims == [0, 2, 5, 7, 8, 9] and chosen.episodes == [0, 1, 2]
    assert chosen.notes == [
        "Action dimensions: 6 of 10 shown (a0, a2, a5, a7, a8, a9), the 6 with the largest spread (std) of "
        "the raw action; choose others with --dims 0,3,5. Left out: 1, 3-4, 6."
    ]
    assert choose(ds, 0.5, dims="a1,3-4").dims == [1, 3, 4]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--dims", "7"], "action dimension(s) [7] do not exist: choose among 0-1"),
        (["--dims", "vz"], "'vz' is not an index or a range"),
        (["--episodes", "3-1"], "the range '3-1' is empty"),
        (["--episodes", "9"], "episode(s) [9] not in"),
        (["--episodes", ","], "selects nothing"),
    ],
)
def test_bad_selection_is_a_one_line_error(curated, tmp_path, args, message):
    result = CliRunner().invoke(app, [str(curated.root), "--out", str(tmp_path / "r.html"), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "r.html").exists()


def test_phase_quality_is_in_the_summary_only_when_recorded(curated, html_report, tmp_path):
    assert 'id="phase_quality"' not in html_report
    record = {
        "phase_quality": {
            "0": {
                "verdict": "periodic",
                "warning": "phase: use --phase-method cyclic",
                "kendall_tau": {"0": 0.2, "1": None, "2": 0.9},
                "kendall_tau_median": 0.55,
            }
        }
    }
    fx = write_curated_fixture(tmp_path / "quality", curation=record)
    out = tmp_path / "q.html"
    write_report(fx.root, out)
    summary = out.read_text().split('id="section-summary"')[1].split("</section>")[0]
    assert (
        "task 0: verdict periodic; median Kendall tau 0.55; lowest: episode 0 0.20, episode 2 0.90" in summary
    )
    assert "phase: use --phase-method cyclic" in summary
