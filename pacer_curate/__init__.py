"""pacer-curate: PACER progress-aligned curation of imperfect robot demonstrations for LeRobot."""

from pacer_curate.config import CurationConfig, PhaseConfig

__version__ = "0.1.0"
__all__ = ["CurationConfig", "PhaseConfig", "__version__", "curate"]


def __getattr__(name: str):
    if name == "curate":  # lazy: keeps `import pacer_curate` cheap (no torch) for the CLI's --help
        from pacer_curate.pipeline import curate

        return curate
    raise AttributeError(name)
