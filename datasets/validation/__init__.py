"""Validation: findings, the checks of images and boxes, the report, the fix, the checks before writing."""
