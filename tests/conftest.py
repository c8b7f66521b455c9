"""Shared fixtures. Tests are split by layer: engine/, io/, cli/, viz/, policies/, recipes/.

The helper modules ``_cli_utils``, ``_policy_utils`` and ``_viz_utils`` live here; pytest puts this folder on
``sys.path`` because this conftest sits in it, so every layer imports them by name.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")


@pytest.fixture
def seed() -> int:
    """The one seed of a test's random data; change it here to re-run the suite on other draws."""
    return 0


@pytest.fixture
def rng(seed: int) -> np.random.Generator:
    """A generator seeded by :func:`seed`; the only source of randomness in tests that need one."""
    return np.random.default_rng(seed)
