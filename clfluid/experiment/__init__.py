"""Experiments: a YAML file of named stages (simulate, interpolate, render, figure, report) run in dependency order."""
