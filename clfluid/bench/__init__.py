"""Benchmarks: they print figures, they never assert."""
