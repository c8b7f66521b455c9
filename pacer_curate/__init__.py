"""pacer-curate: PACER progress-aligned curation of imperfect robot demonstrations for LeRobot.

Library entry points (the ``pacer-curate`` CLI is a thin layer over them):

- :func:`curate_dataset` (``pacer_curate.curation``): a LeRobot dataset in, a curated LeRobot dataset out;
- :func:`curate` (``pacer_curate.pipeline``): the method on per-frame arrays;
- :class:`CurationConfig` / :class:`PhaseConfig`: every hyperparameter, declared once.
"""

from pacer_curate.config import PRESETS, CurationConfig, PhaseConfig

__version__ = "0.1.0"
__all__ = [
    "PRESETS",
    "CurationConfig",
    "CurationReport",
    "PhaseConfig",
    "__version__",
    "curate",
    "curate_dataset",
]

_LAZY = {
    "curate": "pacer_curate.pipeline",
    "curate_dataset": "pacer_curate.curation",
    "CurationReport": "pacer_curate.curation",
}


def __getattr__(name: str):
    if name in _LAZY:  # lazy: keeps `import pacer_curate` cheap (no torch, no lerobot) for `--help`
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pacer_curate' has no attribute {name!r}")
