"""Repo ids, roots and the Hub, LeRobot's way, against a local stand-in for the Hub API (no network).

The stand-in replaces the few Hub calls LeRobot and pacer_curate.hub make (``snapshot_download``,
``get_safe_version``, ``HfApi`` uploads, ``DatasetCard.push_to_hub``) by copies into and out of a folder.
"""

from __future__ import annotations

import fnmatch
import json
import shutil
from pathlib import Path

import pytest
from _cli_utils import FAST, curation_record, make_dataset, run_cli

IN_CARD = """---
license: cc-by-4.0
tags:
- LeRobot
---
# my arm recording

Four wipes of a table, recorded by hand.
"""


class FakeHub:
    """Datasets at ``folder/<repo_id>``; what is pushed lands there too."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.calls: list[str] = []

    def snapshot_download(self, repo_id, *, local_dir=None, allow_patterns=None, ignore_patterns=None, **_):
        self.calls.append(f"download {repo_id} {allow_patterns}")
        src = self.folder / repo_id
        if not src.is_dir():
            raise FileNotFoundError(f"404 Client Error: repository {repo_id} not found")
        patterns = [allow_patterns] if isinstance(allow_patterns, str) else allow_patterns
        patterns = [p + "*" if p.endswith("/") else p for p in patterns or ["*"]]
        dst = Path(local_dir)
        for path in src.rglob("*"):
            rel = path.relative_to(src).as_posix()
            if path.is_file() and any(fnmatch.fnmatch(rel, p) for p in patterns):
                (dst / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(path, dst / rel)
        return str(dst)

    def api(self):
        hub = self

        class Api:
            def create_repo(self, repo_id, **_):
                (hub.folder / repo_id).mkdir(parents=True, exist_ok=True)

            def upload_folder(self, *, repo_id, folder_path, ignore_patterns=(), **_):
                hub.calls.append(f"upload {repo_id}")
                shutil.copytree(folder_path, hub.folder / repo_id, dirs_exist_ok=True)

            def create_tag(self, *args, **kwargs):
                pass

            def delete_tag(self, *args, **kwargs):
                pass

        return Api

    def push_card(self, card, repo_id, **_):
        (self.folder / repo_id / "README.md").write_text(str(card))


@pytest.fixture
def hub(tmp_path, monkeypatch):
    import huggingface_hub
    import huggingface_hub.constants
    import lerobot.datasets.dataset_metadata as dataset_metadata
    import lerobot.datasets.lerobot_dataset as lerobot_dataset
    import lerobot.utils.constants as constants

    fake = FakeHub(tmp_path / "hub")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setattr(huggingface_hub, "snapshot_download", fake.snapshot_download)
    monkeypatch.setattr(dataset_metadata, "snapshot_download", fake.snapshot_download)
    monkeypatch.setattr(dataset_metadata, "get_safe_version", lambda repo_id, revision, **_: revision)
    monkeypatch.setattr(lerobot_dataset, "HfApi", fake.api())
    monkeypatch.setattr(
        huggingface_hub.DatasetCard, "push_to_hub", lambda card, repo_id, **kw: fake.push_card(card, repo_id)
    )
    monkeypatch.setattr(constants, "HF_LEROBOT_HOME", tmp_path / "home")
    published = make_dataset(tmp_path / "hub" / "me" / "raw")
    (published / "README.md").write_text(IN_CARD)
    (published / "LICENSE").write_text("CC BY 4.0\n")
    return fake


def test_a_repo_id_not_on_disk_is_fetched_tables_only_and_curated(hub, tmp_path):
    assert run_cli(["me/raw", "me/curated", *FAST]) == 0
    fetched = tmp_path / "home" / "me" / "raw"
    assert (fetched / "meta" / "info.json").is_file() and list((fetched / "data").rglob("*.parquet"))
    assert not (fetched / "videos").exists()
    assert all("videos" not in call for call in hub.calls if call.startswith("download"))
    out = tmp_path / "home" / "me" / "curated"
    assert curation_record(out)["summary"]["episodes"] == 4


def test_the_input_card_and_license_reach_out_with_a_curation_section(hub, tmp_path):
    assert run_cli(["me/raw", "me/curated", *FAST]) == 0
    out = tmp_path / "home" / "me" / "curated"
    card = (out / "README.md").read_text()
    assert card.startswith(IN_CARD.rstrip()) and "## Curation (pacer-curate)" in card
    assert '"bins": 12' in card  # the hyperparameters of this run
    assert "- `pacer.action` vs `action`: " in card and "of frames moved by more than 1%" in card
    assert (out / "LICENSE").read_text() == "CC BY 4.0\n"


def test_push_to_hub_uploads_out_with_a_card_that_keeps_the_license(hub, tmp_path):
    assert run_cli(["me/raw", "me/curated", *FAST, "--push-to-hub", "me/curated"]) == 0
    pushed = hub.folder / "me" / "curated"
    assert (pushed / "meta" / "pacer" / "curation.json").is_file()
    card = (pushed / "README.md").read_text()
    assert "license: cc-by-4.0" in card and "Curation (pacer-curate)" in card and "pacer-curate" in card


def test_offline_a_missing_repo_id_is_one_line_naming_hf_hub_offline_and_root(tmp_path, monkeypatch, capsys):
    import huggingface_hub.constants
    import lerobot.utils.constants as constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setattr(constants, "HF_LEROBOT_HOME", tmp_path)
    assert run_cli(["lerobot/pusht", tmp_path / "out", *FAST]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "HF_HUB_OFFLINE" in err and "--root" in err, err
    assert not (tmp_path / "out").exists()


def test_a_missing_repo_on_the_hub_is_one_line(hub, tmp_path, capsys):
    assert run_cli(["me/absent", tmp_path / "out", *FAST]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "me/absent" in err, err


def test_root_is_the_dataset_folder_as_in_lerobot_dataset_root(tmp_path):
    folder = make_dataset(tmp_path / "recorded_here")
    out = tmp_path / "out"
    assert run_cli(["local/name", out, "--root", folder, *FAST]) == 0
    assert json.loads((out / "meta" / "pacer" / "curation.json").read_text())["input"]["path"] == str(
        folder.resolve()
    )
