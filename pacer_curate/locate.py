"""Where IN and OUT are, as LeRobot names datasets: folders, or repo ids ``owner/name``.

LeRobot's convention (``lerobot-train --dataset.repo_id=ID --dataset.root=DIR``): ``root`` *is* the dataset
folder; without it, a repo id lives at ``$HF_LEROBOT_HOME/<repo_id>`` and is downloaded there from the Hub
when absent (:func:`pacer_curate.hub.fetch_dataset`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def looks_like_repo_id(spec: str) -> bool:
    return spec.count("/") == 1 and not spec.startswith((".", "/", "~")) and all(spec.split("/"))


def lerobot_home() -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(HF_LEROBOT_HOME)


def _is_dataset(path: Path) -> bool:
    return (path / "meta" / "info.json").is_file()


def resolve_input(
    spec: str, root: Path | None, log: Callable[[str], None] | None = None
) -> tuple[Path, str | None]:
    """(IN's folder, its repo id or None), as LeRobot resolves ``--dataset.repo_id`` / ``--dataset.root``.

    ``root`` is IN's dataset folder itself. For scripts written against pacer-curate 0.1, where ``--root``
    was the folder *holding* ``owner/name``, ``root/spec`` is still used when ``root`` is not a dataset but
    ``root/spec`` is, with a warning.
    """
    path = Path(spec).expanduser()
    repo_id = spec if looks_like_repo_id(spec) else None
    if root is not None:
        root = Path(root).expanduser()
        if not _is_dataset(root) and not path.is_absolute() and _is_dataset(root / spec):
            if log:
                log(
                    f"warning: --root {root} holds {spec}: --root is now the dataset folder itself "
                    f"(as LeRobot's --dataset.root); pass --root {root / spec}"
                )
            return root / spec, repo_id
        return root, repo_id
    if path.exists() or repo_id is None:
        return path, None
    return lerobot_home() / spec, repo_id


def resolve_output(spec: str, out_root: Path | None, input_repo_id: str | None) -> Path:
    """OUT as a directory; under ``out_root``, or under $HF_LEROBOT_HOME when IN was given as a repo id."""
    path = Path(spec).expanduser()
    if out_root is not None and not path.is_absolute():
        return Path(out_root).expanduser() / spec
    if input_repo_id is not None and looks_like_repo_id(spec) and not path.exists():
        return lerobot_home() / spec
    return path
