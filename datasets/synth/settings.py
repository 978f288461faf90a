"""The settings of one ``lwb synth`` run: what :func:`.synth.write.render_dataset` and
:func:`.synth.write.render_calibration` render and how they write it, as one frozen dataclass.

Importing it imports none of the renderer (the package's ``__init__`` loads its names on first use), so
that ``lwb synth``'s options read their defaults from :class:`SynthSettings` without ``lwb --help``
importing numpy.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.core.config import require, require_choice

from ..synth_limits import (
    FPS_RANGE,
    MAX_DISTANCE_IN,
    MAX_DISTANCES,
    MAX_IMAGES,
    MAX_LOOKS,
    MAX_WALK,
    MIN_STEP,
    SPEED_RANGE,
    check_seed,
)

if TYPE_CHECKING:  # annotations only: the settings module imports none of the renderer
    from .look import Look
    from .odometry import OdometryNoise
    from .profiles import Profile

MODES = ("random", "path", "calibration")
FORMATS = ("voc", "yolo", "coco")


def check_path_numbers(n_images: int, fps: float, speed: float) -> None:
    """The frame rate, speed and walk length of path mode lie in their ranges (:mod:`.synth_limits`)."""
    require(math.isfinite(fps) and FPS_RANGE[0] <= fps <= FPS_RANGE[1], "fps",
            f"lie in [{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}] frames per second", fps)
    require(math.isfinite(speed) and SPEED_RANGE[0] <= speed <= SPEED_RANGE[1], "speed",
            f"lie in [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}] m/s", speed)
    require(speed / fps >= MIN_STEP, "speed / fps", f"be at least {MIN_STEP:g} m between frames",
            (speed, fps))
    require((n_images - 1) * speed / fps <= MAX_WALK, "n_images * speed / fps",
            f"walk at most {MAX_WALK:g} m", (n_images, speed, fps))


def check_formats(formats: Iterable[str]) -> tuple[str, ...]:
    formats = tuple(formats)
    for f in formats:
        require_choice(f, "formats", FORMATS)
    return formats


@dataclass(frozen=True)
class SynthSettings:
    """Everything a synthetic render depends on but the site, the camera and the output folder.

    ``lwb synth``'s flags fill it; the same settings (and inputs) give byte-identical files.

    Parameters
    ----------
    n_images : int or None, default=None
        Number of images, 1 to ``MAX_IMAGES``; required by the random and path modes, unused by
        calibration captures (one per landmark and distance).
    seed : int, default=0
        Seed of poses, people and effects.
    mode : str, default="random"
        ``"random"``: independent poses on the free floor facing landmarks; ``"path"``: one smooth
        walk at ``speed`` m/s filmed at ``fps``, with people walking through; ``"calibration"``:
        :func:`.synth.write.render_calibration`.
    profile : str or Profile or None, default=None
        Camera quality (:mod:`.synth.profiles`); None: ``"robot"`` for
        :func:`.synth.write.render_dataset` (all modes), ``"clean"`` for
        :func:`.synth.write.render_calibration`.
    val_fraction : float, default=0.2
        Share of images in the val split, in [0, 1) (path mode: the last frames).
    formats : tuple of str, default=FORMATS
        Dataset formats to write (any of ``voc``, ``yolo``, ``coco``; none is allowed).
    progress : bool, default=True
        Show a progress bar.
    site_seed : int, default=0
        The landmarks' appearance; best left alone between a training and a test set.
    clutter : int, default=3
        Static non-landmark boxes along the walls.
    min_visible : float, default=0.3
        Landmarks with a smaller visible fraction are not annotated (unused by calibration captures).
    image_mode : str, default="hardlink"
        How the format folders get the images: ``copy``, ``hardlink`` or ``symlink``.
    overwrite : bool, default=False
        The output folder may hold an earlier render: replace it.
    fps : float, default=10.0
        Path mode: frames per second.
    speed : float, default=0.8
        Path mode: walking speed in m/s.
    look : str or Look, default="default"
        The site on another day (any name, see :mod:`.synth.look`): the room, lights, people, clutter,
        distractors and the camera's exposure and white balance change, the landmarks do not.
    looks : int or "random" or tuple of str or None, default=None
        Domain randomization (random mode): the images are rendered in this many randomized looks
        (:func:`.synth.look.training_looks` of the seed), in equal blocks of consecutive images;
        ``"random"``: every image its own look (a scene build per image, about half a second each
        on the ward); a tuple of look names: those looks (another render's, for other poses in the
        same looks). None: every image in ``look``.
    distractors : float or None, default=None
        Expected look-alikes per landmark; None: the profile's.
    backgrounds : str or Path or None, default=None
        A folder of wall and floor photos instead of procedural ones.
    odometry_noise : OdometryNoise or None, default=None
        Path mode: the drift of ``odometry.csv``; None: :class:`.synth.odometry.OdometryNoise`'s defaults.
    kidnap : int, default=0
        Path mode: teleport the robot this many times, spread over the walk.
    kidnap_at : tuple of float, default=()
        Path mode: teleport the robot at these times in seconds instead.
    distances_in : tuple of float, default=40, 45, ..., 100
        Calibration: distances to the landmark centre in inches (as in the thesis), at most
        ``MAX_DISTANCES`` of at most ``MAX_DISTANCE_IN``.
    height : str, default="center"
        Calibration: camera at the landmark's centre height (``"center"``) or at the camera file's
        mount (``"mount"``).
    """

    n_images: int | None = None
    seed: int = 0
    mode: str = "random"
    profile: str | Profile | None = None
    val_fraction: float = 0.2
    formats: tuple[str, ...] = FORMATS
    progress: bool = True
    site_seed: int = 0
    clutter: int = 3
    min_visible: float = 0.3
    image_mode: str = "hardlink"
    overwrite: bool = False
    fps: float = 10.0
    speed: float = 0.8
    look: str | Look = "default"
    looks: int | str | None = None
    distractors: float | None = None
    backgrounds: str | Path | None = None
    odometry_noise: OdometryNoise | None = None
    kidnap: int = 0
    kidnap_at: tuple[float, ...] = ()
    distances_in: tuple[float, ...] = tuple(float(d) for d in range(40, 101, 5))
    height: str = "center"

    def __post_init__(self) -> None:
        require_choice(self.mode, "mode", MODES)
        if self.n_images is not None:
            require(isinstance(self.n_images, int) and 1 <= self.n_images <= MAX_IMAGES, "n_images",
                    f"be a positive integer, at most {MAX_IMAGES}", self.n_images)
        check_seed(self.seed)
        check_seed(self.site_seed, "site_seed")
        require(0 <= self.val_fraction < 1, "val_fraction", "lie in [0, 1)", self.val_fraction)
        if self.mode == "path" and self.n_images is not None:
            check_path_numbers(self.n_images, self.fps, self.speed)
        else:
            require(self.fps > 0 and self.speed > 0, "fps and speed", "be positive", (self.fps, self.speed))
        object.__setattr__(self, "formats", check_formats(self.formats))
        if self.looks is not None:
            if isinstance(self.looks, (list, tuple)):
                object.__setattr__(self, "looks", tuple(self.looks))
            count = isinstance(self.looks, int) and not isinstance(self.looks, bool)
            names = isinstance(self.looks, tuple) and 1 <= len(self.looks) <= MAX_LOOKS and all(
                isinstance(n, str) and n.strip() for n in self.looks)
            require(self.looks == "random" or names or (count and 1 <= self.looks <= MAX_LOOKS), "looks",
                    f"be an integer in [1, {MAX_LOOKS}], 'random' or look names", self.looks)
            require(self.mode == "random", "looks", "be used with mode 'random' (a walk is one day)",
                    self.mode)
            require(isinstance(self.look, str) and self.look == "default", "looks",
                    "replace look: give one of the two", self.look)
        object.__setattr__(self, "kidnap_at", tuple(self.kidnap_at))
        dist_in = tuple(float(d) for d in self.distances_in)
        require(
            0 < len(dist_in) <= MAX_DISTANCES and all(0 < d <= MAX_DISTANCE_IN for d in dist_in),
            "distances_in",
            f"be a non-empty list of at most {MAX_DISTANCES} distances in (0, {MAX_DISTANCE_IN:g}] inches",
            list(dist_in),
        )
        object.__setattr__(self, "distances_in", dist_in)
