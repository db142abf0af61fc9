"""Experiments: a YAML file of named stages (simulate, interpolate, render, figure, report,
validate, ...) run in dependency order; the stage kinds live in :mod:`clfluid.experiment.kinds`."""

from clfluid.errors import ExperimentError

__all__ = ["ExperimentError"]
