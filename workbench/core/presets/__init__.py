"""Site and camera presets shipped with the package."""
