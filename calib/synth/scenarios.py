"""Named benchmark scenarios and calibration sets of rendered views.

:data:`SCENARIO_NAMES` / ``_SCENARIOS`` are the table of named single-view
scenarios (camera, distortion, square size in pixels, pose, render options)
that :func:`make_scenario` renders; :func:`render_calibration_set` renders
views of a board with a realistic spread of poses, for calibration.  The
scenario cameras (``_scenario_camera``) have ``fx / fy = 1.01`` and an
off-centre principal point so that a swapped x / y shows.

Conventions
-----------
- Image sizes are ``(width, height)`` in pixels; pixel coordinates (x, y),
  integer values pixel centres.
- The scenario board is (9, 6) inner corners of 25 mm squares: board units
  are mm; distances are in board units, angles in degrees.

Layering: the top of :mod:`calib.synth`, above the renderer, the poses, the
camera and the board.
"""

from __future__ import annotations

import numpy as np

from calib.synth.board import Board
from calib.synth.camera import Camera
from calib.synth.poses import _squares_regular, board_in_view, pose_looking_at
from calib.synth.renderer import SyntheticImage, render_board

__all__ = [
    "SCENARIO_NAMES",
    "make_scenario",
    "render_calibration_set",
]


# --------------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------------

SCENARIO_NAMES: tuple[str, ...] = (
    "frontal",
    "tilted",
    "blur2",
    "noisy",
    "barrel",
    "lowcontrast",
    "small",
    "5mp",
    "wide",
    "sharp",
    "sharp05",
)
"""Names accepted by :func:`make_scenario`."""

_SQUARE_MM = 25.0

WIDE_ANGLE_DIST = (-0.40, 0.15, 3e-4, -2e-4, -0.02)
"""OpenCV distortion of the wide-angle scenes (k1, k2, p1, p2, k3): strong barrel."""


def _scenario_camera(image_size, hfov_deg, dist=(), offset=(3.7, -2.6)) -> Camera:
    # fx != fy and an off-centre principal point, so that a swapped x/y shows
    return Camera.from_fov(image_size, hfov_deg, dist=dist, fx_over_fy=1.01, principal_offset=offset)


def _distance_for_square(camera: Camera, board: Board, square_px: float) -> float:
    return float(camera.K[0, 0] * board.square_size / square_px)


# name -> (image size, hfov, dist, square px, tilt, tilt axis, roll, shift, render kwargs)
_SCENARIOS: dict[str, dict] = {
    "frontal": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                    tilt=8.0, axis=30.0, roll=3.0, shift=(4.0, 6.0), render={}),
    "tilted": dict(size=(1280, 960), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=60.0,
                   tilt=62.0, axis=80.0, roll=4.0, shift=(0.0, 0.0), render={}),
    "blur2": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                  tilt=12.0, axis=120.0, roll=-5.0, shift=(-3.0, 2.0), render=dict(blur_sigma=2.0)),
    "noisy": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                  tilt=10.0, axis=60.0, roll=6.0, shift=(2.0, -4.0), render=dict(noise_sigma=7.0)),
    "barrel": dict(size=(1280, 960), hfov=90.0, dist=(-0.35, 0.12, 4e-4, -3e-4, -0.015), square_px=None,
                   fill=0.80, tilt=15.0, axis=45.0, roll=2.0, shift=(0.0, 0.0), render={}),
    "lowcontrast": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                        tilt=15.0, axis=-30.0, roll=-3.0, shift=(0.0, 0.0),
                        render=dict(black=90.0, white=140.0, illumination=(0.3, -0.15, 0.0))),
    "small": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=12.0,
                  tilt=20.0, axis=10.0, roll=7.0, shift=(-60.0, 40.0), render={}),
    "5mp": dict(size=(2592, 1944), hfov=60.0, dist=(-0.12, 0.05, 2e-4, -1e-4), square_px=160.0,
                tilt=25.0, axis=135.0, roll=-4.0, shift=(30.0, -20.0), render={}),
    "wide": dict(size=(1280, 960), hfov=85.0, dist=WIDE_ANGLE_DIST, square_px=None, fill=0.90,
                 tilt=20.0, axis=60.0, roll=3.0, shift=(0.0, 0.0), render={}, pattern=(11, 8)),
    # Sharp focus, edges within a degree of the pixel rows and columns: where
    # the pixel area (not a Gaussian) shapes the edge profile.  The
    # non-integer square size puts the corners at many sub-pixel phases.
    "sharp": dict(size=(640, 480), hfov=60.0, dist=(-0.01, 0.0, 0.0, 0.0), square_px=43.37,
                  tilt=1.0, axis=30.0, roll=0.4, shift=(0.3, 0.7), render=dict(blur_sigma=0.8, noise_sigma=1.5)),
    "sharp05": dict(size=(640, 480), hfov=60.0, dist=(-0.01, 0.0, 0.0, 0.0), square_px=41.71,
                    tilt=0.5, axis=-60.0, roll=-0.3, shift=(-0.4, 0.2), render=dict(blur_sigma=0.55, noise_sigma=1.5)),
}


def make_scenario(name: str, *, seed: int = 0) -> SyntheticImage:
    """Render one of the named benchmark scenarios.

    Parameters
    ----------
    name : str
        One of :data:`SCENARIO_NAMES`:

        ``"frontal"``
            640x480, hfov 60 deg, mild barrel (k1 = -0.05), squares ~44 px,
            tilt 8 deg; blur 1 px, noise 2 levels, levels 30 / 220.
        ``"tilted"``
            1280x960, tilted 62 deg about an axis 80 deg from the board's x
            axis: squares ~60 px along it, ~28 px across.
        ``"blur2"``
            as frontal with blur sigma 2 px.
        ``"noisy"``
            as frontal with noise sigma 7 grey levels.
        ``"barrel"``
            1280x960, hfov 90 deg, k1 = -0.35, k2 = 0.12, k3 = -0.015 and
            small tangential terms; the board spans ~80% of the width so
            its lines visibly curve.
        ``"lowcontrast"``
            levels 90 / 140 with a +-30% horizontal and +-15% vertical
            illumination gradient.
        ``"small"``
            squares ~12 px, off-centre.
        ``"5mp"``
            2592x1944, squares ~160 px, tilt 25 deg, k1 = -0.12, k2 = 0.05.
        ``"wide"``
            1280x960, hfov 85 deg, :data:`WIDE_ANGLE_DIST` (k1 = -0.40,
            k2 = 0.15, k3 = -0.02), an (11, 8) board spanning ~90% of the
            width, tilt 20 deg: the outer columns are close to the border,
            where the lines bend most.
        ``"sharp"``
            sharp focus: 640x480, blur 0.8 px, noise 1.5 levels, edges within
            a degree of the pixel rows and columns (tilt 1 deg, roll 0.4 deg,
            k1 = -0.01), squares 43.37 px so that the corners fall at many
            sub-pixel phases.
        ``"sharp05"``
            as sharp with blur 0.55 px, squares 41.71 px, tilt 0.5 deg.

        All but ``"wide"`` use a (9, 6) board of 25 mm squares with a one-square margin,
        ``fx / fy = 1.01`` and a principal point (+3.7, -2.6) px from the
        image centre; the whole board and margin are in the image and
        ``cv2.findChessboardCorners`` finds every one of them.
    seed : int
        Noise seed.

    Returns
    -------
    SyntheticImage
        With ``name`` set.
    """
    if name not in _SCENARIOS:
        raise ValueError(f"name must be one of {', '.join(SCENARIO_NAMES)}; got {name!r}")
    spec = _SCENARIOS[name]
    camera = _scenario_camera(spec["size"], spec["hfov"], spec["dist"])
    board = Board(spec.get("pattern", (9, 6)), _SQUARE_MM, margin=1.0)
    if spec["square_px"] is not None:
        distance = _distance_for_square(camera, board, spec["square_px"])
    else:  # board (squares + margin) spanning a fraction of the image width, pinhole estimate
        cols = board.pattern_size[0]
        width_board = board.square_size * (cols + 1 + 2 * board.margin)
        distance = camera.K[0, 0] * width_board / (spec["fill"] * camera.width)
    rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=spec["tilt"],
                                 tilt_axis_deg=spec["axis"], roll_deg=spec["roll"], shift_px=spec["shift"])
    return render_board(camera, rvec, tvec, board, rng=seed, name=name, **spec["render"])


_MAX_ATTEMPTS = 400


def render_calibration_set(
    n_views: int,
    *,
    camera: Camera | None = None,
    board: Board | None = None,
    seed: int = 0,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    max_tilt_deg: float = 50.0,
    fill_range: tuple[float, float] = (0.35, 0.65),
    **render_kwargs,
) -> list[SyntheticImage]:
    """Render views of a board with a realistic spread of poses, for calibration.

    Parameters
    ----------
    n_views : int
        Number of views, >= 1.
    camera : Camera, optional
        Default: 1280x960, hfov 80 deg, ``fx / fy = 1.01``, principal point
        (+3.7, -2.6) px off centre, barrel distortion
        ``(-0.30, 0.09, 3e-4, -2e-4, -0.01)``.
    board : Board, optional
        Default: (9, 6) inner corners, 25 mm squares, one-square margin.
    seed : int
        Seed of the poses and of the noise (view i uses ``seed`` and ``i``).
    blur_sigma, noise_sigma : float
        As :func:`render_board`.
    max_tilt_deg : float
        Largest tilt; tilts are drawn uniformly in ``[0, max_tilt_deg]``.
    fill_range : (float, float)
        Range of the board's width (squares and margin) as a fraction of
        the image width; ``(0.6, 0.95)`` puts the board near the border.
    **render_kwargs
        Passed on to :func:`render_board` (``black``, ``white``,
        ``illumination``, ``bit_depth``, ...).

    Returns
    -------
    list of SyntheticImage
        ``n_views`` views, named ``"view00"``, ``"view01"``, ...

    Notes
    -----
    View i aims the board centre at one of nine anchors (centre, the four
    corners, the four mid-sides of the image, in a shuffled cycle), at a
    distance where the board spans `fill_range` (35-65%) of the image width, with a random
    tilt axis and roll (+-20 deg); tilts are relative to the line of sight
    (see :func:`pose_looking_at`).  A pose is accepted when the whole board
    and margin are inside the image with a clearance of ``4 blur + 3``
    pixels and no grid step is below 10 px or 0.4 of the median step;
    otherwise it is redrawn, the anchor drifting towards the centre.
    """
    if isinstance(n_views, bool) or int(n_views) != n_views or n_views < 1:
        raise ValueError(f"n_views must be an integer >= 1; got {n_views!r}")
    if not (0.0 <= max_tilt_deg < 85.0):
        raise ValueError(f"max_tilt_deg must be in [0, 85) degrees; got {max_tilt_deg!r}")
    if camera is None:
        camera = _scenario_camera((1280, 960), 80.0, (-0.30, 0.09, 3e-4, -2e-4, -0.01))
    if board is None:
        board = Board((9, 6), _SQUARE_MM, margin=1.0)
    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    cols, rows = board.pattern_size
    width_board = board.square_size * (cols + 1 + 2 * board.margin)
    anchors = np.array([[0, 0], [-1, -1], [1, -1], [-1, 1], [1, 1], [0, -1], [0, 1], [-1, 0], [1, 0]], float)
    order = np.concatenate([rng.permutation(len(anchors)) for _ in range(n_views // len(anchors) + 1)])
    clearance = 4.0 * blur_sigma + 3.0
    views = []
    for i_view in range(int(n_views)):
        anchor = anchors[order[i_view]]
        for attempt in range(_MAX_ATTEMPTS):
            fill = rng.uniform(*fill_range)
            distance = camera.K[0, 0] * width_board / (fill * w)
            tilt = rng.uniform(0.0, max_tilt_deg)
            axis = rng.uniform(0.0, 180.0)
            roll = rng.uniform(-20.0, 20.0)
            reach = (1.0 - fill) * (1.0 - attempt / _MAX_ATTEMPTS)  # drift towards the centre on retries
            shift = anchor * np.array([0.5 * w, 0.5 * h]) * reach + rng.normal(0.0, 0.02, 2) * [w, h]
            rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=tilt, tilt_axis_deg=axis,
                                         roll_deg=roll, shift_px=tuple(shift), face_camera=True)
            if board_in_view(board, camera, rvec, tvec, clearance_px=clearance) and _squares_regular(
                board, camera, rvec, tvec
            ):
                break
        else:  # pragma: no cover - the last attempts are centred, moderately sized boards
            raise RuntimeError("could not place the board in the image")
        views.append(render_board(camera, rvec, tvec, board, blur_sigma=blur_sigma, noise_sigma=noise_sigma,
                                  rng=np.random.default_rng([seed, i_view]), name=f"view{i_view:02d}",
                                  **render_kwargs))
    return views
