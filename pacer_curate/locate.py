"""Where IN and OUT are: directories, or repo ids ``owner/name`` resolved under ``$HF_LEROBOT_HOME``."""

from __future__ import annotations

from pathlib import Path


def looks_like_repo_id(spec: str) -> bool:
    return spec.count("/") == 1 and not spec.startswith((".", "/", "~")) and all(spec.split("/"))


def _lerobot_home() -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(HF_LEROBOT_HOME)


def resolve_input(spec: str, root: Path | None) -> tuple[Path, str | None]:
    """IN as a directory, or a repo id ``owner/name`` under ROOT (default $HF_LEROBOT_HOME)."""
    path = Path(spec).expanduser()
    if root is not None and not path.is_absolute():
        return Path(root).expanduser() / spec, spec
    if path.exists() or not looks_like_repo_id(spec):
        return path, None
    return _lerobot_home() / spec, spec


def resolve_output(spec: str, out_root: Path | None, input_repo_id: str | None) -> Path:
    """OUT as a directory; under ``out_root``, or under $HF_LEROBOT_HOME when IN was given as a repo id."""
    path = Path(spec).expanduser()
    if out_root is not None and not path.is_absolute():
        return Path(out_root).expanduser() / spec
    if input_repo_id is not None and looks_like_repo_id(spec) and not path.exists():
        return _lerobot_home() / spec
    return path
