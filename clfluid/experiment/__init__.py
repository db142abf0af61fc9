"""Experiments: a YAML file of named stages (simulate, interpolate, render, figure, report) run in dependency order."""

from clfluid.errors import ClfluidError


class ExperimentError(ClfluidError, ValueError):
    """A stage cannot be done from what is on disk (a figure or report input is missing or
    not what it needs). ``str(err)`` is meant for the user."""
