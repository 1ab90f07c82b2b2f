"""Benchmarks (run as `python -m bench.<name>`); not part of the service package."""
