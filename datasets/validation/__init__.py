"""Validation: the checks of images and boxes, the report, the fix, the checks before writing (the
findings they report: :mod:`workbench.datasets.findings`)."""
