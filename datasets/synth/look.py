"""Looks: the site on another day. Walls, floor, ceiling, lights, people, clutter and the camera's mood.

A :class:`Look` changes everything a visitor would see change between two days in the same
building (fresh paint, other lights switched on, a window's sun, other people, boxes moved, the
camera's exposure, white balance and noise), and nothing of the landmarks' own appearance: their
textures depend on the site name and ``site_seed`` only, so a detector trained on one look can be
evaluated on another, as on the real site a week later.

Any name is a look: :func:`get_look` draws its parameters from :func:`texels.stable_seed` of the
name (and the site seed). ``"default"`` is the look the renderer had before looks existed (the same
walls, floor, ceiling, clutter and people; neutral white light from the same direction, plus two
ceiling panels). ``"seed:N"`` (N a non-negative integer) is the look numbered N, for sweeps.

``"rand:N"`` is number N of the *randomized* looks, the training distribution of domain
randomization (Tobin et al., 2017; Prakash et al., 2019): a much wider spread of everything that is
not a landmark than the named looks have: one to four lights from candle-warm to overcast-blue,
dim or bright bounced light, procedural noise surfaces instead of tiles and paint, more or less
clutter, people and look-alike distractors, and a camera with another exposure bias, white balance,
noise, blur and JPEG quality. ``lwb synth --looks K`` renders each image in one of K of them,
:func:`training_looks` names which; a named look (``evening-shift``) or a ``seed:N`` look is never
one of them, so it stays held out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from workbench.core.config import require

from ..synth_limits import MAX_LOOKS, MAX_SEED
from .profiles import Profile
from .texels import stable_seed, texture_rng

DEFAULT = "default"
SEED_PREFIX = "seed:"
RANDOM_PREFIX = "rand:"
SURFACES = ("procedural", "noise")  # the room's textures: tiles, planks and paint, or coloured noise
NEUTRAL_K = 6500.0  # the white point: a light of this colour temperature tints nothing
KELVIN_STRENGTH = 0.45  # share of a light's colour that survives the camera's automatic white balance


@dataclass(frozen=True)
class Light:
    """One light source of a look.

    Parameters
    ----------
    kind : str
        ``"panel"``: a ceiling panel, a soft point light on the ceiling that lights downward;
        ``"window"``: a directional light (daylight through a window).
    power : float
        Relative strength; the scene scales all lights together so that the floor's mean
        brightness is the same in every look (the look's ``exposure`` sets the brightness).
    kelvin : float, default=6500
        Colour temperature; 6500 K is neutral.
    at : (float, float), default=(0.5, 0.5)
        Panels: the position as fractions of the room's bounding box (x, y).
    direction : (float, float, float) or None, default=None
        Windows: the unit vector towards the light; None takes the site's own light direction
        (the one the renderer used before looks existed, from the site name and seed).
    """

    kind: str
    power: float
    kelvin: float = NEUTRAL_K
    at: tuple[float, float] = (0.5, 0.5)
    direction: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        require(self.kind in ("panel", "window"), "light kind", "be 'panel' or 'window'", self.kind)
        require(self.power >= 0, "light power", "be >= 0", self.power)
        require(1000 <= self.kelvin <= 20000, "light kelvin", "lie in [1000, 20000]", self.kelvin)


@dataclass(frozen=True)
class Look:
    """A site's look on one day (see the module docstring). Build it with :func:`get_look`.

    Parameters
    ----------
    name : str
        The look's name, as written to manifest.json and groundtruth.jsonl.
    seed : int
        The stable seed of the room's textures, clutter placement, people and distractors. The
        default look's is 0, which keeps the room the renderer drew before looks existed.
    lights : tuple of Light
        Two to four light sources.
    ambient : float, default=0.62
        The light that comes from everywhere (bounced light), relative to the lights' total.
    ambient_kelvin : float, default=6500
        Its colour temperature.
    exposure : float, default=1.0
        Multiplies the centre of the profile's exposure gain range.
    white_balance : (float, float, float), default=(1.0, 1.0, 1.0)
        Per-channel RGB gains: the camera's white balance error on that day (the profile's random
        colour cast varies around it).
    noise_offset : float, default=0.0
        Grey levels added to the profile's read-noise range (a dimmer day needs more gain); a
        profile without noise (``clean``) stays without.
    surfaces : {"procedural", "noise"}, default="procedural"
        The floor's, walls' and ceiling's textures: tiles, planks and paint, or coloured noise.
    clutter_scale, people_scale, distractor_scale : float, default=1.0
        Multiply the scene's clutter count, the profile's people and the look-alike distractor rate.
    blur_scale : float, default=1.0
        Multiplies the profile's motion-blur probability and its defocus sigma.
    jpeg_shift : int, default=0
        Added to the profile's JPEG quality range (kept within [20, 98]).
    """

    name: str
    seed: int
    lights: tuple[Light, ...]
    ambient: float = 0.62
    ambient_kelvin: float = NEUTRAL_K
    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise_offset: float = 0.0
    surfaces: str = "procedural"
    clutter_scale: float = 1.0
    people_scale: float = 1.0
    distractor_scale: float = 1.0
    blur_scale: float = 1.0
    jpeg_shift: int = 0

    def __post_init__(self) -> None:
        require(bool(self.name.strip()), "look", "be a non-empty name", self.name)
        require(len(self.lights) >= 1, "look lights", "hold at least one light", len(self.lights))
        require(0 <= self.ambient <= 1, "look ambient", "lie in [0, 1]", self.ambient)
        require(0.2 <= self.exposure <= 5, "look exposure", "lie in [0.2, 5]", self.exposure)
        require(self.noise_offset >= 0, "look noise_offset", "be >= 0", self.noise_offset)
        require(
            len(self.white_balance) == 3 and all(0.5 <= g <= 2 for g in self.white_balance),
            "look white_balance",
            "be three gains in [0.5, 2]",
            self.white_balance,
        )
        require(self.surfaces in SURFACES, "look surfaces", f"be one of {SURFACES}", self.surfaces)
        for name in ("clutter_scale", "people_scale", "distractor_scale", "blur_scale"):
            value = getattr(self, name)
            require(math.isfinite(value) and 0 <= value <= 4, f"look {name}", "lie in [0, 4]", value)
        require(-60 <= self.jpeg_shift <= 60, "look jpeg_shift", "lie in [-60, 60]", self.jpeg_shift)

    @property
    def is_default(self) -> bool:
        return self.name == DEFAULT

    def camera_profile(self, profile: Profile) -> Profile:
        """``profile`` as the camera behaves on this day: exposure, white balance, noise, blur, JPEG."""
        neutral = (self.exposure, self.white_balance, self.noise_offset, self.blur_scale, self.jpeg_shift,
                   self.people_scale) == (1.0, (1.0, 1.0, 1.0), 0, 1.0, 0, 1.0)
        if neutral:
            return profile
        lo, hi = profile.gain
        noise = profile.noise_sigma
        if noise[1] > 0:
            noise = (noise[0] + self.noise_offset, noise[1] + self.noise_offset)
        wb = tuple(a * b for a, b in zip(profile.white_balance, self.white_balance))
        q_lo, q_hi = (min(98, max(20, q + self.jpeg_shift)) for q in profile.jpeg_quality)
        d_lo, d_hi = profile.defocus_sigma
        return replace(
            profile,
            gain=(lo * self.exposure, hi * self.exposure),
            noise_sigma=noise,
            white_balance=wb,
            motion_blur_prob=min(1.0, profile.motion_blur_prob * self.blur_scale),
            defocus_sigma=(d_lo * self.blur_scale, d_hi * self.blur_scale),
            jpeg_quality=(q_lo, q_hi),
            people_mean=profile.people_mean * self.people_scale,
            people_max=round(profile.people_max * self.people_scale),
        )

    def describe(self) -> dict:
        """JSON-ready parameters, for manifest.json."""
        return {
            "name": self.name,
            "exposure": round(self.exposure, 4),
            "white_balance": [round(g, 4) for g in self.white_balance],
            "noise_offset": round(self.noise_offset, 3),
            "ambient": round(self.ambient, 4),
            "ambient_kelvin": round(self.ambient_kelvin),
            "surfaces": self.surfaces,
            "clutter_scale": round(self.clutter_scale, 4),
            "people_scale": round(self.people_scale, 4),
            "distractor_scale": round(self.distractor_scale, 4),
            "blur_scale": round(self.blur_scale, 4),
            "jpeg_shift": self.jpeg_shift,
            "lights": [
                {
                    "kind": li.kind,
                    "power": round(li.power, 4),
                    "kelvin": round(li.kelvin),
                    **({"at": [round(a, 4) for a in li.at]} if li.kind == "panel" else {}),
                    **(
                        {"direction": [round(a, 4) for a in li.direction]} if li.direction is not None else {}
                    ),
                }
                for li in self.lights
            ],
        }


def kelvin_rgb(kelvin: float, strength: float = KELVIN_STRENGTH) -> np.ndarray:
    """RGB gains ``(3,) float`` of a light's colour temperature, relative to 6500 K, luminance 1.

    Tanner Helland's fit of the black-body colours; ``strength`` keeps that share of the colour
    (a camera's automatic white balance removes the rest).
    """

    def rgb(k: float) -> np.ndarray:
        t = k / 100
        r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
        g = (
            99.4708025861 * math.log(t) - 161.1195681661
            if t <= 66
            else 288.1221695283 * (t - 60) ** -0.0755148492
        )
        b = 255.0 if t >= 66 else 0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307
        return np.clip(np.array([r, g, b]), 1.0, 255.0)

    c = rgb(kelvin) / rgb(NEUTRAL_K)
    c = 1 + strength * (c / (0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2]) - 1)
    return c / (0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2])


def _default_look() -> Look:
    return Look(
        DEFAULT,
        0,
        (
            Light("window", 0.32),  # the site's own direction, as before looks existed
            Light("panel", 0.12, at=(0.3, 0.5)),
            Light("panel", 0.12, at=(0.7, 0.5)),
        ),
    )


def _drawn_look(name: str, seed: int) -> Look:
    rng = np.random.default_rng(seed)
    n_panels = int(rng.integers(1, 4))
    lights = [
        Light(
            "panel",
            float(rng.uniform(0.25, 0.6)),
            float(rng.uniform(2800, 6500)),
            (float(rng.uniform(0.15, 0.85)), float(rng.uniform(0.15, 0.85))),
        )
        for _ in range(n_panels)
    ]
    if n_panels == 1 or rng.random() < 0.7:  # two to four sources
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(0.25, 0.8)
        d = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
        lights.append(
            Light("window", float(rng.uniform(0.15, 0.5)), float(rng.uniform(5000, 8000)), direction=d)
        )
    wb = 1 + rng.uniform(-0.06, 0.06, 3)
    wb = wb / (0.3 * wb[0] + 0.59 * wb[1] + 0.11 * wb[2])
    return Look(
        name,
        seed,
        tuple(lights),
        ambient=float(rng.uniform(0.45, 0.65)),
        ambient_kelvin=float(rng.uniform(4000, 7500)),
        # the camera meters every image (Profile.auto_exposure), so a day's exposure is a metering bias
        exposure=float(math.exp(rng.uniform(math.log(0.85), math.log(1.15)))),
        white_balance=(float(wb[0]), float(wb[1]), float(wb[2])),
        noise_offset=float(rng.uniform(0.0, 2.0)),
    )


def _randomized_look(name: str, seed: int) -> Look:
    """A draw of the randomized training distribution (see the module docstring): wide on purpose."""
    rng = np.random.default_rng([seed, 25])
    n_panels = int(rng.integers(0, 4))
    lights = [
        Light("panel", float(rng.uniform(0.1, 0.8)), float(rng.uniform(2200, 9000)),
              (float(rng.uniform(0.05, 0.95)), float(rng.uniform(0.05, 0.95))))
        for _ in range(n_panels)
    ]
    if n_panels == 0 or rng.random() < 0.6:
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(0.1, 1.3)
        d = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
        power, kelvin = float(rng.uniform(0.1, 0.8)), float(rng.uniform(3500, 12000))
        lights.append(Light("window", power, kelvin, direction=d))
    wb = 1 + rng.uniform(-0.15, 0.15, 3)
    wb = np.clip(wb / (0.3 * wb[0] + 0.59 * wb[1] + 0.11 * wb[2]), 0.5, 2.0)
    return Look(
        name,
        seed,
        tuple(lights),
        ambient=float(rng.uniform(0.3, 0.8)),
        ambient_kelvin=float(rng.uniform(3000, 9000)),
        exposure=float(math.exp(rng.uniform(math.log(0.65), math.log(1.5)))),
        white_balance=(float(wb[0]), float(wb[1]), float(wb[2])),
        noise_offset=float(rng.uniform(0.0, 5.0)),
        surfaces=str(rng.choice(SURFACES, p=[0.6, 0.4])),
        clutter_scale=float(rng.uniform(0.3, 2.5)),
        people_scale=float(rng.uniform(0.0, 2.0)),
        distractor_scale=float(rng.uniform(0.5, 2.5)),
        blur_scale=float(rng.uniform(0.3, 2.5)),
        jpeg_shift=int(rng.integers(-25, 8)),
    )


def training_looks(k: int, seed: int) -> list[str]:
    """The names of the ``k`` randomized looks a render with ``seed`` draws from (``lwb synth --looks``).

    Their numbers come from a stable hash of (seed, index), so two renders with other seeds share
    none but by chance, and no named or ``seed:N`` look is ever among them.
    """
    require(isinstance(k, int) and 1 <= k <= MAX_LOOKS, "looks", f"be an integer in [1, {MAX_LOOKS}]", k)
    return [f"{RANDOM_PREFIX}{stable_seed('training-look', seed, i) % (MAX_SEED + 1)}" for i in range(k)]


def _numbered(name: str, prefix: str) -> str:
    """``prefix + N`` with N canonical (``seed:007`` and ``seed:7`` are one look), N checked."""
    n = name[len(prefix) :]
    # isdecimal, not isdigit: int() refuses a superscript digit; N is bounded as every seed is,
    # its length first (int() refuses more than 4300 digits)
    digits = n.lstrip("0") or "0"
    require(n.isdecimal() and len(digits) <= len(str(MAX_SEED)) and int(digits) <= MAX_SEED,
            "look", f"be a name, {SEED_PREFIX}N or {RANDOM_PREFIX}N with N a non-negative integer up to "
            f"{MAX_SEED}", name)
    return f"{prefix}{int(n)}"


def get_look(name: str | Look, site_seed: int = 0) -> Look:
    """The look called ``name`` (any name; see the module docstring), or a :class:`Look` as given.

    ``"seed:N"`` must carry a non-negative integer N up to ``MAX_SEED``. The parameters of every look
    but the default are drawn from a stable hash of the name and ``site_seed``.
    """
    if isinstance(name, Look):
        return name
    require(isinstance(name, str) and bool(name.strip()), "look", "be a non-empty name", name)
    if name == DEFAULT:
        return _default_look()
    if name.startswith(RANDOM_PREFIX):
        name = _numbered(name, RANDOM_PREFIX)
        return _randomized_look(name, stable_seed("random-look", name, site_seed))
    if name.startswith(SEED_PREFIX):
        name = _numbered(name, SEED_PREFIX)
    return _drawn_look(name, stable_seed("look", name, site_seed))


def look_rng(look: Look, *parts: object) -> np.random.Generator:
    """A generator for one of the look's random choices (distractor placement, ...)."""
    return texture_rng("look-part", look.name, look.seed, *parts)
