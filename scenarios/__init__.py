"""Scenario files, the runner that wires plant and controller together, metrics, plots, CLI."""
