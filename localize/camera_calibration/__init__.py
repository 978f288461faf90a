"""Camera calibration from photos of a board: the intrinsics, the mount, the report and the settings."""
