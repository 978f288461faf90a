"""Landmark Workbench: teach a camera to find itself in one known building from landmark boxes."""

__version__ = "0.1.0"
