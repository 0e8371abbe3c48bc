"""Shared fixtures: seeded synthetic boards rendered once per session, and the CLI tests' board config."""

from pathlib import Path

import numpy as np
import pytest

RENDERED_K = np.array([[560.0, 0.0, 322.4], [0.0, 554.0, 236.1], [0.0, 0.0, 1.0]])  # fx != fy, cx, cy off centre
"""The camera of :func:`rendered_photos`."""
RENDERED_DIST = (-0.22, 0.06, 2e-4, -1e-4, 0.0)
BOARD_YAML = """\
board:
  pattern: [{cols}, 6]
  square_size: 25 mm
detector:
  method: {method}
calibration:
  coefficients: 5
{extra}"""


@pytest.fixture(scope="session")
def rendered_photos(tmp_path_factory):
    """``get(n)``: a folder of n rendered 640x480 photos of a 9x6 board (25 mm squares), made once per n.

    Blur 0.8 px, noise 1.5 grey levels, barrel distortion; the camera is
    ``get.K`` and ``get.dist`` (OpenCV's 5 coefficients).
    """
    import cv2

    from calib.demo import demo_poses
    from calib.synth import Board, Camera, render_board

    cache: dict[int, Path] = {}

    def get(n: int) -> Path:
        if n not in cache:
            camera = Camera(K=RENDERED_K, dist=RENDERED_DIST, image_size=(640, 480))
            board = Board((9, 6), 25.0, margin=1.0)
            folder = tmp_path_factory.mktemp(f"photos{n}")
            for i, (rvec, tvec) in enumerate(demo_poses(n, camera, board, 3, 0.8)):
                view = render_board(camera, rvec, tvec, board, blur_sigma=0.8, noise_sigma=1.5,
                                    rng=np.random.default_rng(i))
                assert cv2.imwrite(str(folder / f"img{i:02d}.png"), view.image)
            cache[n] = folder
        return cache[n]

    get.K = RENDERED_K  # type: ignore[attr-defined]
    get.dist = RENDERED_DIST  # type: ignore[attr-defined]
    return get


@pytest.fixture(scope="session")
def board_yaml():
    """``write(folder, cols=9, method="opencv", extra="", name="board.yaml")``: the CLI tests' config file."""

    def write(folder: Path, *, cols: int = 9, method: str = "opencv", extra: str = "", name: str = "board.yaml"
              ) -> Path:
        p = Path(folder) / name
        p.write_text(BOARD_YAML.format(cols=cols, method=method, extra=extra))
        return p

    return write

DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def scenario():
    """Render a named synthetic scenario once per session (seed 0)."""
    from calib.synth import make_scenario

    cache = {}

    def get(name, seed=0):
        if (name, seed) not in cache:
            cache[name, seed] = make_scenario(name, seed=seed)
        return cache[name, seed]

    return get


def _scenarios_with_coarse_corners(names):
    """``{name: (scene, coarse corners (N, 2) float64, window radius (N,))}`` of the named accuracy scenarios.

    The coarse corners are ``cv2.findChessboardCorners``'s (x, y) pixels, the
    radius :func:`calib.refine.grid.window_radius`'s for the whole board.
    """
    import cv2

    from calib.refine.grid import window_radius
    from calib.synth import make_scenario

    out = {}
    for name in names:
        scene = make_scenario(name)
        pattern = tuple(scene.pattern_size)
        found, coarse = cv2.findChessboardCorners(scene.image, pattern)
        assert found, name
        coarse = coarse.reshape(-1, 2).astype(np.float64)
        out[name] = (scene, coarse, window_radius(coarse, pattern_size=pattern))
    return out


@pytest.fixture(scope="session")
def scenarios_with_coarse_corners():
    """The function ``names -> {name: (scene, coarse corners, window radius)}`` (:func:`_scenarios_with_coarse_corners`)."""
    return _scenarios_with_coarse_corners


@pytest.fixture(scope="session")
def data_dir():
    """The shared real-photo folder; tests using it skip when it is absent."""
    if not DATA_DIR.is_dir():
        pytest.skip(f"real photo sets not present at {DATA_DIR}")
    return DATA_DIR


def pytest_configure(config):
    """Give child processes a Ctrl-C to react to, however pytest was started.

    A process started in the background of a non-interactive shell (``cmd &``,
    ``nohup``) inherits SIGINT ignored, and so do the ``calib`` processes the
    Ctrl-C tests start, which then never see the SIGINT they are sent.  A
    handler here (not SIG_IGN) makes their SIGINT the default again.
    """
    import signal

    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
