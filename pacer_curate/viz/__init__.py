"""Inspection of a curation: the Rerun recording (:mod:`.inspect`) and the static report (:mod:`.report`).

``log_curation`` is imported lazily so that ``import pacer_curate.viz`` does not load rerun.
"""

from __future__ import annotations

from typing import Any

__all__ = ["log_curation"]


def __getattr__(name: str) -> Any:
    if name == "log_curation":
        from pacer_curate.viz.inspect import log_curation

        return log_curation
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
