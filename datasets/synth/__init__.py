"""The synthetic site: render a site's room and landmarks with exact ground truth for boxes, ranges and poses.

>>> from workbench.datasets.synth import SynthSettings, render_dataset
>>> result = render_dataset("ward", "robot-cam", "/tmp/ward", SynthSettings(n_images=200))  # doctest: +SKIP

Modules: :mod:`.profiles` (camera quality), :mod:`.look` (the site on another day: room, lights,
people, the camera's exposure and white balance), :mod:`.textures` (procedural textures),
:mod:`.lighting` (the look's lights: baked into the room, a factor per object face),
:mod:`.distractors` (look-alikes not in the map), :mod:`.faces` (textured plane patches),
:mod:`.scene` (faces built once per site, camera and look), :mod:`.geometry` (lens, clipping),
:mod:`.render` (the rasteriser and the ground truth), :mod:`.effects` (photometric effects),
:mod:`.poses` (where the camera stands, people), :mod:`.write` (whole datasets).
"""

from ..synth_settings import FORMATS, MODES, SynthSettings
from .look import Light, Look, get_look
from .poses import CalibrationCapture, calibration_captures, path_poses, random_pose, sample_people
from .profiles import PROFILES, Profile, get_profile
from .render import LandmarkTruth, View, render, render_view
from .scene import Person, Scene, SceneSettings, build_scene
from .write import SynthResult, render_calibration, render_dataset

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
