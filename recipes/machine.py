"""One line that says which machine produced a recipe's numbers (every figure in docs/ carries it)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def describe_machine() -> str:
    """CPU model, core count and Python version, e.g. ``Intel(R) Xeon(R) Processor, 2 cores, no GPU, ...``."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores, no GPU (CPU-only run), "
        f"Python {platform.python_version()}"
    )
