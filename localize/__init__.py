"""Localization from landmark boxes: ranging, calibration, trilateration solvers, uncertainty (no torch)."""
