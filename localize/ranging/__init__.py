"""Ranging: a landmark's box in pixels -> its range and bearing (pinhole, projective fit,
gates, per-landmark focal calibration)."""
