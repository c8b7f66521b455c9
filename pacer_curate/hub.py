"""The Hugging Face Hub, LeRobot's way: fetch IN by repo id, carry its card and license, push OUT.

- :func:`fetch_dataset`: an IN repo id that is not on disk is downloaded to ``$HF_LEROBOT_HOME/<repo_id>``,
  as ``LeRobotDataset(repo_id)`` would put it: ``meta/`` through ``LeRobotDatasetMetadata`` (which resolves
  the codebase-version revision), then the tables (and the videos only when asked) with ``snapshot_download``
  at that revision. Offline (``HF_HUB_OFFLINE=1``) it refuses in one line naming the fix.
- :func:`curated_card`: OUT's ``README.md``: IN's dataset card (if any) plus a curation section (tool
  version, preset and hyperparameters, summary), keeping IN's license.
- :func:`push_dataset`: OUT goes up with ``LeRobotDataset.push_to_hub`` and that card.

Tested offline against a local stand-in for the Hub API (tests/io/test_hub.py); not run against the real Hub
from this project's CI.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pacer_curate.dataset_io import DatasetError

CARD_FILES = ("README.md",)
LICENSE_FILES = ("LICENSE", "LICENSE.md", "LICENSE.txt")
"""Files of IN carried to OUT unchanged (the card gets a curation section)."""


def hub_offline() -> bool:
    import huggingface_hub.constants

    return bool(huggingface_hub.constants.HF_HUB_OFFLINE)


def fetch_dataset(repo_id: str, root: Path, *, revision: str | None = None, videos: bool = False) -> Path:
    """Download the LeRobot dataset ``repo_id`` into ``root`` (tables only unless ``videos``)."""
    if hub_offline():
        raise DatasetError(
            f"input '{repo_id}' is not on disk ({root}) and the Hub is offline (HF_HUB_OFFLINE=1): unset "
            "HF_HUB_OFFLINE to download it, or pass --root DATASET_FOLDER"
        )
    import huggingface_hub
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    try:
        meta = LeRobotDatasetMetadata(repo_id, root=root, revision=revision)
        patterns = ["data/*", "data/**", *CARD_FILES, *LICENSE_FILES]
        if videos:
            patterns += ["videos/*", "videos/**"]
        huggingface_hub.snapshot_download(
            repo_id, repo_type="dataset", revision=meta.revision, local_dir=root, allow_patterns=patterns
        )
    except Exception as err:  # network, auth, missing repo: one line naming the repo
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DatasetError(
            f"could not download '{repo_id}' from the Hub ({message}); check the repo id and your "
            "connection (huggingface-cli login for private datasets), or pass --root DATASET_FOLDER"
        ) from None
    return root


def read_card(root: Path) -> tuple[str, str | None]:
    """(card text without its YAML header, license) of the dataset at ``root`` ("" and None if absent)."""
    path = root / "README.md"
    if not path.is_file():
        return "", None
    from huggingface_hub import DatasetCard

    try:
        card = DatasetCard.load(path)
    except Exception:  # a README that is not a card: keep its text as it is
        return path.read_text(errors="replace"), None
    return card.text, card.data.get("license")


def curation_section(record: dict[str, Any]) -> str:
    """The markdown section pacer-curate adds to OUT's card."""
    s = record["summary"]
    hyper = json.dumps(record["hyperparameters"], indent=2, sort_keys=True)
    return (
        "## Curation (pacer-curate)\n\n"
        f"Curated with pacer-curate {record['tool']['version']} (PACER: progress-aligned curation) from "
        f"`{record['input'].get('repo_id') or Path(record['input']['path']).name}` "
        f"(LeRobot {record['input']['codebase_version']}, input fingerprint "
        f"`{record['input']['fingerprint_sha256'][:16]}`). Added per-frame columns: `pacer.phase` (task "
        "phase), `pacer.weight` (trust weight), `pacer.action` (repaired action label); run record in "
        "`meta/pacer/curation.json`.\n\n"
        f"- episodes / frames: {s['episodes']} / {s['frames']}\n"
        f"- mean trust weight: {s['mean_weight']:.3f}; frames with w < {s['low_weight_threshold']}: "
        f"{s['frac_low_weight']:.1%}\n"
        f"{_labels_line(s)}\n"
        f"<details><summary>hyperparameters</summary>\n\n```json\n{hyper}\n```\n</details>\n"
    )


def _labels_line(s: dict[str, Any]) -> str:
    """How far `pacer.action` moved from `action` (a card line; empty for records without it)."""
    from pacer_curate.metrics import describe_label_change

    text = describe_label_change(s)
    return "" if text is None else f"- `pacer.action` vs `action`: {text}\n"


def curated_card(in_root: Path, record: dict[str, Any]) -> bytes:
    """OUT's README.md: IN's card (header and license kept) followed by the curation section."""
    path = in_root / "README.md"
    original = path.read_text(errors="replace") if path.is_file() else ""
    separator = "\n\n" if original.strip() else ""
    return (original.rstrip() + separator + curation_section(record)).encode()


def push_dataset(root: Path, repo_id: str, *, private: bool | None = None, push_videos: bool = True) -> None:
    """Push OUT to the Hub with LeRobot's ``push_to_hub``; the card keeps IN's text and license."""
    if hub_offline():
        raise DatasetError(
            f"--push-to-hub {repo_id}: the Hub is offline (HF_HUB_OFFLINE=1); unset it to push, or push "
            f"later with LeRobotDataset('{repo_id}', root='{root}').push_to_hub()"
        )
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    text, license = read_card(root)
    try:
        dataset = LeRobotDataset(repo_id, root=root, download_videos=False)
        dataset.push_to_hub(
            license=license,
            tags=["pacer-curate"],
            private=private,
            push_videos=push_videos,
            dataset_description=text,
        )
    except Exception as err:
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DatasetError(
            f"--push-to-hub {repo_id} failed ({message}); OUT is complete at {root}: fix the cause (e.g. "
            "huggingface-cli login) and push again"
        ) from None
