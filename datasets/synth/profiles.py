"""Camera quality profiles: how clean or how hard the rendered images are.

A profile is independent of the camera file (which sets resolution, intrinsics and distortion):
``lwb synth ward robot-cam --profile cheap`` and ``lwb synth ward phone-cam --profile clean`` are
both valid. Every range is sampled per image from the image's own generator.

=========  ===================================================================================
profile    what it models
=========  ===================================================================================
clean      a perfect pinhole sensor: no people, fixed lighting, no noise or blur, no
           look-alike distractors, JPEG 95. For geometry checks and ranging calibration.
robot      a robot's fixed-focus camera in a busy ward: a few people walking, exposure and
           light-gradient changes, mild noise, occasional horizontal motion blur, JPEG 75-92,
           0.3 look-alike distractors per landmark.
cheap      a low-cost webcam or an old phone: more people, strong exposure swings and colour
           casts, heavy noise, soft optics, motion blur in any direction, JPEG 35-70,
           0.3 distractors per landmark.
=========  ===================================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from workbench.core.config import require, require_choice

MAX_DISTRACTORS = 5.0  # per landmark; more would crowd the free floor the camera needs


@dataclass(frozen=True)
class Profile:
    """Per-image randomisation ranges; ``(lo, hi)`` pairs are sampled uniformly.

    Every default is the ``clean`` profile's: a perfect pinhole sensor with nothing randomised, so a
    profile names only what its camera adds. benchmarks/synth_speed.py times each profile.

    Parameters
    ----------
    name : str
        The profile's name (``clean``, ``robot``, ``cheap``, or one's own).
    people_mean : float, default=0.0
        Poisson mean of the moving people per image.
    people_max : int, default=0
        At most this many people per image.
    occluder_share : float, default=0.5
        The share of the people placed between the camera and a landmark.
    gain : (float, float), default=(1.0, 1.0)
        Global exposure gain.
    gradient : float, default=0.0
        The largest relative brightness change across the image (a light from one side).
    color_cast : float, default=0.0
        The largest relative per-channel gain (white balance error).
    vignette : float, default=0.0
        Relative darkening in the corners.
    noise_sigma : (float, float), default=(0.0, 0.0)
        Read noise, grey levels.
    shot_noise : float, default=0.0
        Extra noise sigma at full white (it grows with the square root of brightness), grey levels.
    motion_blur_prob : float, default=0.0
        The probability that an image is motion-blurred.
    motion_blur_px : (float, float), default=(0.0, 0.0)
        Blur length in pixels (under 1.5 px: no blur).
    motion_blur_any_direction : bool, default=False
        False: mostly horizontal blur (a robot turning); True: in any direction.
    defocus_sigma : (float, float), default=(0.0, 0.0)
        Gaussian blur sigma in pixels (up to 0.3: no blur).
    downsample : float, default=1.0
        Sensor resolution relative to the image (cheap sensors upscale).
    jpeg_quality : (int, int), default=(95, 95)
        JPEG quality of the written image.
    white_balance : (float, float, float), default=(1.0, 1.0, 1.0)
        Per-channel RGB gains the random colour cast varies around (a look sets it: the camera's
        white balance on that day).
    auto_exposure : bool, default=False
        Meter every image as a camera's auto-exposure does: the gain first brings the render's mean
        luma to :data:`~workbench.datasets.synth.effects.AE_TARGET`, then ``gain`` (and the look's
        exposure) vary around it. Without it a brighter day (more light on the landmarks' faces)
        would reach the sensor unmetered, as no real camera lets it.
    distractors : float, default=0.0
        Expected look-alike objects per landmark that are not in the map (hard negatives).
    """

    name: str
    people_mean: float = 0.0  # Poisson mean of moving people per image
    people_max: int = 0
    occluder_share: float = 0.5  # share of people placed between the camera and a landmark
    gain: tuple[float, float] = (1.0, 1.0)  # global exposure gain
    gradient: float = 0.0  # max relative brightness change across the image (a light from one side)
    color_cast: float = 0.0  # max relative per-channel gain (white balance error)
    vignette: float = 0.0  # relative darkening in the corners
    noise_sigma: tuple[float, float] = (0.0, 0.0)  # read noise, grey levels
    shot_noise: float = 0.0  # extra noise sigma at full white, grey levels
    motion_blur_prob: float = 0.0
    motion_blur_px: tuple[float, float] = (0.0, 0.0)  # blur length in pixels
    motion_blur_any_direction: bool = False  # False: mostly horizontal (a robot turning)
    defocus_sigma: tuple[float, float] = (0.0, 0.0)  # Gaussian blur sigma in pixels
    downsample: float = 1.0  # sensor resolution relative to the image (cheap sensors upscale)
    jpeg_quality: tuple[int, int] = (95, 95)
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    distractors: float = 0.0
    auto_exposure: bool = False

    def __post_init__(self) -> None:
        require(self.people_mean >= 0, "people_mean", "be >= 0", self.people_mean)
        require(self.people_max >= 0, "people_max", "be >= 0", self.people_max)
        require(0 <= self.occluder_share <= 1, "occluder_share", "lie in [0, 1]", self.occluder_share)
        for name in ("gain", "noise_sigma", "motion_blur_px", "defocus_sigma", "jpeg_quality"):
            lo, hi = getattr(self, name)
            require(0 <= lo <= hi, name, "be a (low, high) pair with 0 <= low <= high", (lo, hi))
        require(
            self.jpeg_quality[0] >= 1 and self.jpeg_quality[1] <= 100,
            "jpeg_quality",
            "lie in [1, 100]",
            self.jpeg_quality,
        )
        require(0 < self.downsample <= 1, "downsample", "lie in (0, 1]", self.downsample)
        require(0 <= self.motion_blur_prob <= 1, "motion_blur_prob", "lie in [0, 1]", self.motion_blur_prob)
        require(
            len(self.white_balance) == 3 and all(g > 0 for g in self.white_balance),
            "white_balance",
            "be three positive gains",
            self.white_balance,
        )
        require(
            0 <= self.distractors <= MAX_DISTRACTORS,
            "distractors",
            f"lie in [0, {MAX_DISTRACTORS}]",
            self.distractors,
        )

    def without_people(self) -> Profile:
        return replace(self, people_mean=0.0, people_max=0)


PROFILES: dict[str, Profile] = {
    "clean": Profile("clean"),
    "robot": Profile(
        "robot",
        people_mean=1.5,
        people_max=4,
        occluder_share=0.5,
        gain=(0.7, 1.2),
        gradient=0.25,
        color_cast=0.04,
        vignette=0.15,
        noise_sigma=(1.0, 3.5),
        shot_noise=2.0,
        motion_blur_prob=0.3,
        motion_blur_px=(2.0, 7.0),
        defocus_sigma=(0.0, 0.6),
        jpeg_quality=(75, 92),
        distractors=0.3,
        auto_exposure=True,
    ),
    "cheap": Profile(
        "cheap",
        people_mean=2.5,
        people_max=6,
        occluder_share=0.6,
        gain=(0.5, 1.4),
        gradient=0.4,
        color_cast=0.12,
        vignette=0.35,
        noise_sigma=(3.0, 8.0),
        shot_noise=5.0,
        motion_blur_prob=0.45,
        motion_blur_px=(2.0, 11.0),
        motion_blur_any_direction=True,
        defocus_sigma=(0.5, 1.3),
        downsample=0.6,
        jpeg_quality=(35, 70),
        distractors=0.3,
        auto_exposure=True,
    ),
}


def get_profile(profile: str | Profile) -> Profile:
    """A profile by name (``clean``, ``robot``, ``cheap``), or a :class:`Profile` as given."""
    if isinstance(profile, Profile):
        return profile
    require_choice(profile, "profile", PROFILES)
    return PROFILES[profile]
