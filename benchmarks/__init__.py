"""Benchmarks of pacer-curate (``python -m benchmarks.scale`` writes docs/performance.md)."""
