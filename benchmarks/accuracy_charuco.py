"""ChArUco corner accuracy: calib vs OpenCV's CharucoDetector corners, vs the bound for the markers' support.

For every scenario of :data:`calib.synth.charuco.CHARUCO_SCENARIOS` and
``--seeds`` noise seeds (the same noise-free render, re-noised), three
detectors run on the rendered image:

- ``opencv``: ``cv2.aruco.CharucoDetector.detectBoard``'s corners;
- ``opencv+subpix``: those through ``cv2.cornerSubPix`` 11x11;
- ``calib``: those corners refined by calib with the markers masked out
  (:func:`calib.charuco.refine_charuco`).

Printed per scenario: ids found, corner RMS error to the exact truth (px) over
the ids each found, the CRLB (RMS over the corners calib placed of the
bound for exactly the pixels the junction fit selects,
:func:`calib.refine.junction.junction_pixels`: at the true corner, edge
angles and blur, in the radius each corner was fitted in (``radius_px``,
per seed), the band pixels near the two edges and the plateau pixels out to
1.5 radii, in the image, in the fit's own marker mask
(:func:`calib.charuco.fit_support`: the detected and placed markers with
the clearance for the first fit's blur); no outlier rejection, the pattern
being exact), and
the targets: calib <= 0.5x the best OpenCV baseline and <= 1.5x the bound,
and calib finds at least OpenCV's ids.

    uv run python benchmarks/accuracy_charuco.py --seeds 3
"""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np


def renoise(synthetic, seed: int) -> np.ndarray:
    """The noise-free image with fresh noise of the same sigma, quantised to 8 bits."""
    rng = np.random.default_rng(1000 + seed)
    noisy = synthetic.image_float + rng.normal(0.0, synthetic.noise_sigma, synthetic.image_float.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def run_scenario(name: str, seeds: int) -> dict:
    from calib.charuco import detect_charuco, fit_support, square_radius
    from calib.crlb import crlb_for_synthetic, synthetic_edge_angles
    from calib.refine.junction import junction_pixels
    from calib.synth.charuco import make_charuco_scenario

    synthetic, inside, board = make_charuco_scenario(name, seed=0)
    truth = synthetic.corners
    radius = square_radius(board, board.ids, truth)
    theta = synthetic_edge_angles(synthetic)

    def fit_bound(found):
        """The bound of the corners calib placed, for the pixels its junction fit selects."""
        ok = np.isfinite(found.corners).all(1)
        ids, fit_radius = found.ids[ok], found.radius_px[ok]
        blur = float(np.median(found.details.junction.sigma_blur[found.status == "ok"]))
        masked = np.asarray(synthetic.image_float, np.float64).copy()
        masked[~fit_support(masked.shape, board, found.ids, found.coarse, found.marker_corners, found.marker_ids,
                            blur)] = np.nan  # the fit's own marker mask
        chosen = junction_pixels(masked, truth[ids], theta[ids], np.full(len(ids), float(synthetic.blur_sigma)),
                                 fit_radius, linear=np.zeros((len(ids), 6)))
        pixels = [np.zeros((0, 2), np.intp)] * len(truth)
        for i, p in zip(ids, chosen):
            pixels[i] = p
        r = radius.copy()
        r[ids] = fit_radius
        with np.errstate(divide="ignore", invalid="ignore"):
            return crlb_for_synthetic(synthetic, radius=r, pixels=pixels)[ids]

    errs: dict[str, list] = {"opencv": [], "opencv+subpix": [], "calib": []}
    ids_missing = 0
    n_ids = {"opencv": 0, "calib": 0}
    crlb_sq = []
    for seed in range(seeds):
        image = renoise(synthetic, seed)
        cv = detect_charuco(image, board, method="opencv")
        ours = detect_charuco(image, board)
        n_ids["opencv"] += len(cv.ids)
        n_ids["calib"] += int(np.isfinite(ours.corners).all(1).sum())
        placed = ours.ids[np.isfinite(ours.corners).all(1)]
        ids_missing += len(set(cv.ids) - set(placed))
        if not cv.found:
            continue
        sub = cv2.cornerSubPix(image, cv.coarse.astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)).reshape(-1, 2)
        errs["opencv"].append(cv.corners - truth[cv.ids])
        errs["opencv+subpix"].append(sub - truth[cv.ids])
        ok = np.isfinite(ours.corners).all(1)
        errs["calib"].append(ours.corners[ok] - truth[ours.ids[ok]])
        crlb_sq.append(fit_bound(ours) ** 2)
    rms = {k: float(np.sqrt(np.mean(np.sum(np.concatenate(v) ** 2, 1)))) if v else float("nan")
           for k, v in errs.items()}
    crlb = float(np.sqrt(np.mean(np.concatenate(crlb_sq)))) if crlb_sq else float("nan")
    return dict(name=name, rms=rms, crlb=crlb, ids=n_ids, missing=ids_missing, inside=int(inside.sum()),
                n=board.n_points, radius=float(np.median(radius[inside])))


def main(argv=None) -> int:
    from calib.synth.charuco import CHARUCO_SCENARIOS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=list(CHARUCO_SCENARIOS), choices=list(CHARUCO_SCENARIOS))
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"{'scenario':16s} {'ids cv/calib':>13s} {'in img':>6s} {'r px':>5s} {'opencv':>7s} {'+subpix':>7s} "
          f"{'calib':>7s} {'CRLB':>7s} {'c/best':>6s} {'c/CRLB':>6s}  targets")
    all_ok = True
    for name in args.scenarios:
        r = run_scenario(name, args.seeds)
        best = min(r["rms"]["opencv"], r["rms"]["opencv+subpix"])
        a, b = r["rms"]["calib"] / best, r["rms"]["calib"] / r["crlb"]
        ok = a <= 0.5 and b <= 1.5 and r["missing"] == 0
        all_ok &= ok
        print(f"{name:16s} {r['ids']['opencv']:6d}/{r['ids']['calib']:<6d} {r['inside']:6d} {r['radius']:5.1f} "
              f"{r['rms']['opencv']:7.4f} {r['rms']['opencv+subpix']:7.4f} {r['rms']['calib']:7.4f} "
              f"{r['crlb']:7.4f} {a:6.2f} {b:6.2f}  {'met' if ok else 'NOT MET'}"
              + (f" ({r['missing']} of OpenCV's ids not placed)" if r["missing"] else ""))
    print(f"all ChArUco targets met: {'yes' if all_ok else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
