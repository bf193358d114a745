"""Command line and composition root: the one place that wires the SITL and the autopilot together."""
