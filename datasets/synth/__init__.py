"""The synthetic site: render a site's room and landmarks with exact ground truth for boxes, ranges and poses.

>>> from workbench.datasets.synth import SynthSettings, render_dataset
>>> result = render_dataset("ward", "robot-cam", "/tmp/ward", SynthSettings(n_images=200))  # doctest: +SKIP

Modules: :mod:`.profiles` (camera quality), :mod:`.look` (the site on another day: room, lights,
people, the camera's exposure and white balance), :mod:`.textures` (procedural textures),
:mod:`.lighting` (the look's lights: baked into the room, a factor per object face),
:mod:`.distractors` (look-alikes not in the map), :mod:`.faces` (textured plane patches),
:mod:`.scene` (faces built once per site, camera and look), :mod:`.geometry` (lens, clipping),
:mod:`.raster` (the rasteriser and the ground truth), :mod:`.effects` (photometric effects),
:mod:`.poses` (where the camera stands, people), :mod:`.write` (whole datasets).
"""

# Each name is imported on first use (PEP 562), so that ``workbench.datasets.synth.settings`` (read by
# ``lwb synth --help``) imports none of the renderer.
_WHERE = {
    "FORMATS": ".settings",
    "MODES": ".settings",
    "SynthSettings": ".settings",
    "Light": ".look",
    "Look": ".look",
    "get_look": ".look",
    "CalibrationCapture": ".poses",
    "calibration_captures": ".poses",
    "path_poses": ".poses",
    "random_pose": ".poses",
    "sample_people": ".poses",
    "PROFILES": ".profiles",
    "Profile": ".profiles",
    "get_profile": ".profiles",
    "LandmarkTruth": ".raster",
    "View": ".raster",
    "render": ".raster",
    "render_view": ".raster",
    "Person": ".scene",
    "Scene": ".scene",
    "SceneSettings": ".scene",
    "build_scene": ".scene",
    "SynthResult": ".write",
    "render_calibration": ".write",
    "render_dataset": ".write",
}


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


__all__ = [
    "FORMATS",
    "MODES",
    "PROFILES",
    "CalibrationCapture",
    "LandmarkTruth",
    "Light",
    "Look",
    "Person",
    "Profile",
    "Scene",
    "SceneSettings",
    "SynthResult",
    "SynthSettings",
    "View",
    "build_scene",
    "calibration_captures",
    "get_look",
    "get_profile",
    "path_poses",
    "random_pose",
    "render",
    "render_calibration",
    "render_dataset",
    "render_view",
    "sample_people",
]
