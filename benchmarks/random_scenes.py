"""Corner accuracy on random synthetic scenes, against the Cramér-Rao bound and OpenCV.

The scenarios of ``benchmarks/accuracy.py`` are fixed; this draws scenes at
random (camera, distortion, board, pose, blur, noise, levels, illumination)
to check that calib's accuracy is general rather than tuned::

    uv run python benchmarks/random_scenes.py [--scenes 24] [--seed 7]

For each scene that ``cv2.findChessboardCorners`` finds, it prints calib's
RMS corner error (px, radial), its ratio to the Cramér-Rao bound
(``calib.crlb.crlb_for_synthetic``) and to the better of
``cv2.cornerSubPix`` (5x5) and ``cv2.findChessboardCornersSB`` with
``CALIB_CB_ACCURACY``, and the number of corners calib did not refine.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

import calib
from calib.crlb import crlb_for_synthetic
from calib.synth import Board, Camera, board_in_view, match_to_truth, pose_looking_at, render_board

CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def _rms(errors):
    return float(np.sqrt(np.nanmean(np.sum(errors**2, axis=1))))


def random_scene(rng: np.random.Generator, index: int):
    """One random scene, or None if no valid pose was drawn."""
    w, h = [(640, 480), (800, 600), (1024, 768), (1280, 960)][rng.integers(4)]
    k1 = rng.uniform(-0.4, 0.1)
    k2 = rng.uniform(-0.05, 0.15) if k1 < -0.2 else 0.0
    camera = Camera.from_fov(
        (w, h), rng.uniform(50, 90), dist=(k1, k2, rng.normal(0, 5e-4), rng.normal(0, 5e-4), 0.0),
        fx_over_fy=rng.uniform(0.99, 1.01), principal_offset=tuple(rng.normal(0, 5, 2)),
    )
    board = Board([(9, 6), (11, 8), (7, 5), (8, 6)][rng.integers(4)], 25.0, 1.0)
    for _ in range(20):
        tilt = rng.uniform(0, 60)
        try:
            rvec, tvec = pose_looking_at(
                board, camera, distance=rng.uniform(300, 900), tilt_deg=tilt, tilt_axis_deg=rng.uniform(0, 180),
                roll_deg=rng.uniform(-30, 30), shift_px=tuple(rng.uniform(-0.25, 0.25, 2) * [w, h]),
            )
        except ValueError:
            continue
        if board_in_view(board, camera, rvec, tvec, clearance_px=5):
            break
    else:
        return None
    black = rng.uniform(10, 80)
    params = dict(
        blur_sigma=rng.uniform(0.6, 2.5), noise_sigma=rng.uniform(0.5, 6), black=black,
        white=rng.uniform(black + 40, 250),
        illumination=(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0)),
    )
    try:
        shot = render_board(camera, rvec, tvec, board, rng=index, **params)
    except ValueError:  # edges too close for the renderer (tiny, oblique board)
        return None
    return shot, tilt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=24)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print("| # | image | pattern | tilt | k1 | blur | noise | levels | square (px) | calib RMS (px) | / CRLB | / best OpenCV | not refined |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios, vs_cv, missing, n_corners = [], [], 0, 0
    for i in range(args.scenes):
        drawn = random_scene(rng, i)
        if drawn is None:
            continue
        shot, tilt = drawn
        pattern = shot.board.pattern_size
        ok, coarse = cv2.findChessboardCorners(shot.image, pattern)
        if not ok:
            print(f"| {i} | | {pattern} | {tilt:.0f} | | | | | | not found by cv2.findChessboardCorners | | | |")
            continue
        result = calib.refine_corners(shot.image, coarse, pattern_size=pattern)
        rms = _rms(match_to_truth(result.corners, shot.corners, pattern))
        opencv = cv2.cornerSubPix(shot.image, coarse.copy(), (5, 5), (-1, -1), CRITERIA)
        best = _rms(match_to_truth(opencv, shot.corners, pattern))
        sb_ok, sb = cv2.findChessboardCornersSB(shot.image, pattern, flags=cv2.CALIB_CB_ACCURACY)
        if sb_ok:
            best = min(best, _rms(match_to_truth(sb, shot.corners, pattern)))
        bound = float(np.sqrt(np.mean(crlb_for_synthetic(shot) ** 2)))
        bad = int((result.status != "ok").sum())
        ratios.append(rms / bound)
        vs_cv.append(rms / best)
        missing += bad
        n_corners += len(result.status)
        w, h = shot.camera.image_size
        print(f"| {i} | {w}x{h} | {pattern} | {tilt:.0f} | {shot.camera.dist[0]:+.2f} | {shot.blur_sigma:.1f} | "
              f"{shot.noise_sigma:.1f} | {shot.black:.0f}/{shot.white:.0f} | {np.median(2 * result.radius):.0f} | "
              f"{rms:.4f} | {rms / bound:.2f} | {rms / best:.2f} | {bad} |")
    ratios, vs_cv = np.array(ratios), np.array(vs_cv)
    print(f"\n{len(ratios)} scenes: calib / CRLB median {np.median(ratios):.2f}, max {ratios.max():.2f}; "
          f"calib / best OpenCV median {np.median(vs_cv):.2f}, max {vs_cv.max():.2f} "
          f"({(vs_cv > 0.5).sum()} scenes above 0.5); {missing} of {n_corners} corners not refined.")


if __name__ == "__main__":
    main()
