"""The ranges of ``lwb synth``'s numbers, for the renderer's checks and the command's help alike.

Plain constants (no numpy), so that ``lwb --help`` can state them without importing the renderer.
Each bound is where the work a number asks for stops being a data set and becomes a hang or an
allocation no machine has; every loop the renderer runs on these numbers is bounded by them.
"""

from __future__ import annotations

from workbench.core.config import require

MAX_SEED = 2**32 - 1  # scikit-learn's random_state range; the seed is also part of every image name
MAX_IMAGES = 100_000  # random and path modes: hours of rendering, ~10 GB of JPEGs
FPS_RANGE = (0.1, 1000.0)  # path mode, frames per second
SPEED_RANGE = (0.01, 10.0)  # path mode, metres per second: a robot creeping to one running
MIN_STEP = 1e-4  # metres between two frames (speed / fps): the heading is smoothed over 0.5 / step frames
MAX_WALK = 10_000.0  # metres, (frames - 1) * speed / fps: the route is planned before the first frame
# (about 1.5 ms a metre in a building), and a longer walk is a typing error, not a data set
MIN_KIDNAP_GAP = 10  # frames between two random kidnaps, for the tracker to recover
MAX_FLOOR_SIDE = 300.0  # metres: the floor is one texture of 100 texels a metre, under OpenCV's 32767
MAX_FLOOR_AREA = 5000.0  # square metres of the floor's bounding box: about 0.85 MB of scene each
# (4 GB here), and the route grid of path mode, 0.1 m cells, about 20 s to plan on
MAX_LOOKS = MAX_IMAGES  # randomized looks in one render (--looks K): a scene build each, ~0.6 s on the ward
MAX_CLUTTER = 100  # boxes along the walls: each is tried at 40 spots against every box placed
MAX_DISTANCE_IN = 4000.0  # calibration mode: inches (about 100 m), farther than any room
MAX_DISTANCES = 1000  # calibration mode: distances per landmark
MAX_VIEWS = 1000  # calibration-board mode: random views (--images), each sought among 400 random poses
MAX_FLOOR = 100  # calibration-board mode: floor photos (--floor-images)
SUPERSAMPLE = (1, 8)  # calibration-board mode: sub-pixels per pixel and axis (8: 64 rays a pixel held)
MAX_SUBPIXELS = 50_000_000  # calibration-board mode: rays held at once (about 64 bytes each while they
# are computed): a 12 MP camera at --supersample 2, robot-cam at 8; a 48 MP camera at 4 needs far more


def check_seed(seed: object, name: str = "seed") -> None:
    """``seed`` is an integer in ``[0, MAX_SEED]`` (numpy refuses negatives; a huge one makes the
    image names too long for the file system)."""
    require(
        isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED,
        name,
        f"be an integer in [0, {MAX_SEED}]",
        seed,
    )
