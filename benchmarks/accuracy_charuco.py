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
being exact; the fit's four illumination gradients unknowns under the prior
of its last pass, ``ILLUMINATION_SLOPE * CHARUCO_GRADIENT_PRIOR``, as
:func:`calib.crlb.corner_crlb`'s ``gradient_prior``; also printed, the bound
with the gradients known, as before, and free, without a prior), and
the targets: calib <= 0.5x the best OpenCV baseline and <= 1.5x the bound,
and calib finds at least OpenCV's ids.

A scenario with occluders (``charuco-occluded``,
:data:`calib.synth.charuco.CHARUCO_OCCLUDERS`) measures every detector on
the corners no occluder reaches (:func:`calib.synth.charuco.occluded_corners`),
the bound for the fit's pixels farther than ``3 blur + 1`` px from an
occluder, and counts the occluded corners each returns.  Its extra target:
calib returns no occluded corner whose error exceeds 3x its own sigma, and
places every id OpenCV finds that is not occluded.

:func:`run_scenario` and :func:`markdown_rows` are also
``benchmarks/accuracy.py``'s ChArUco rows.

    uv run python benchmarks/accuracy_charuco.py --seeds 3
"""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np


def renoise(synthetic, seed: int, jpeg: int | None = None) -> np.ndarray:
    """The noise-free image with fresh noise of the same sigma, quantised to 8 bits.

    With `jpeg`, the image is then JPEG-compressed at that quality (1-100,
    ``cv2.imencode``, baseline, as a grey image) and decoded again: the
    photos of ``benchmarks/charuco_real.py`` are JPEGs of quality 75.
    """
    rng = np.random.default_rng(1000 + seed)
    noisy = synthetic.image_float + rng.normal(0.0, synthetic.noise_sigma, synthetic.image_float.shape)
    image = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    if jpeg is None:
        return image
    _, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg)])
    return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)


def run_scenario(name: str, seeds: int, jpeg: int | None = None) -> dict:
    """One scenario over `seeds` noise seeds: ids found, RMS errors, the bound, the occluded corners returned.

    With `jpeg`, every image is JPEG-compressed at that quality first (:func:`renoise`); the
    bound still has white noise only.

    Returns
    -------
    dict
        ``rms`` (px, per detector, over the corners no occluder reaches),
        ``crlb`` (px; the gradients under the fit's prior), ``crlb_known``
        and ``crlb_free`` (px; the gradients known, and free), ``ids`` (corners placed, per detector), ``missing``
        (OpenCV's ids not occluded that calib did not place), ``occluded``
        (corners in view an occluder reaches), ``occluded_returned`` (per
        detector), ``occluded_unflagged`` (calib's occluded corners off by
        more than 3x their sigma), ``inside``, ``n``, ``radius``.
    """
    from calib.charuco import CHARUCO_GRADIENT_PRIOR, detect_charuco, fit_support, square_radius
    from calib.crlb import crlb_for_synthetic, synthetic_edge_angles
    from calib.refine.junction import ILLUMINATION_SLOPE, junction_pixels
    from calib.synth.charuco import CHARUCO_OCCLUDERS, make_charuco_scenario, occluded_corners, occluder_distance

    synthetic, inside, board = make_charuco_scenario(name, seed=0)
    truth = synthetic.corners
    radius = square_radius(board, board.ids, truth)
    theta = synthetic_edge_angles(synthetic)
    occluders = CHARUCO_OCCLUDERS.get(name, ())
    occluded = occluded_corners(truth, occluders, synthetic.blur_sigma)
    # pixels an occluder reaches (3 blur + 1 px) carry nothing of the junction
    clear = occluder_distance(synthetic.image_float.shape, occluders) > 3.0 * synthetic.blur_sigma + 1.0

    def fit_bound(found):
        """(N, 3) bounds of the corners calib placed, for the pixels its junction fit selects.

        Columns: the gradients under the last pass's prior, known, free.
        """
        ok = np.isfinite(found.corners).all(1) & ~occluded[found.ids]
        ids, fit_radius = found.ids[ok], found.radius_px[ok]
        blur = float(np.median(found.details.junction.sigma_blur[found.status == "ok"]))
        masked = np.asarray(synthetic.image_float, np.float64).copy()
        masked[~fit_support(masked.shape, board, found.ids, found.coarse, found.marker_corners, found.marker_ids,
                            blur)] = np.nan  # the fit's own marker mask
        masked[~clear] = np.nan
        chosen = junction_pixels(masked, truth[ids], theta[ids], np.full(len(ids), float(synthetic.blur_sigma)),
                                 fit_radius, linear=np.zeros((len(ids), 6)))
        pixels = [np.zeros((0, 2), np.intp)] * len(truth)
        for i, p in zip(ids, chosen):
            pixels[i] = p
        r = radius.copy()
        r[ids] = fit_radius
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.stack([crlb_for_synthetic(synthetic, radius=r, pixels=pixels, gradient_prior=g)[ids]
                             for g in (ILLUMINATION_SLOPE * CHARUCO_GRADIENT_PRIOR, None, np.inf)], axis=1)

    errs: dict[str, list] = {"opencv": [], "opencv+subpix": [], "calib": []}
    ids_missing = 0
    n_ids = {"opencv": 0, "calib": 0}
    returned = {"opencv": 0, "calib": 0}
    unflagged = 0
    crlb_sq = []
    for seed in range(seeds):
        image = renoise(synthetic, seed, jpeg)
        cv = detect_charuco(image, board, method="opencv")
        ours = detect_charuco(image, board)
        placed = np.isfinite(ours.corners).all(1)
        n_ids["opencv"] += len(cv.ids)
        n_ids["calib"] += int(placed.sum())
        ids_missing += len(set(cv.ids[~occluded[cv.ids]]) - set(ours.ids[placed]))
        returned["opencv"] += int(occluded[cv.ids].sum())
        hidden = placed & occluded[ours.ids]
        returned["calib"] += int(hidden.sum())
        miss = np.linalg.norm(ours.corners[hidden] - truth[ours.ids[hidden]], axis=1)
        unflagged += int(np.sum(~(miss <= 3.0 * ours.sigma_px[hidden])))
        if not cv.found:
            continue
        sub = cv2.cornerSubPix(image, cv.coarse.astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)).reshape(-1, 2)
        seen = ~occluded[cv.ids]
        errs["opencv"].append(cv.corners[seen] - truth[cv.ids[seen]])
        errs["opencv+subpix"].append(sub[seen] - truth[cv.ids[seen]])
        ok = placed & ~occluded[ours.ids]
        errs["calib"].append(ours.corners[ok] - truth[ours.ids[ok]])
        crlb_sq.append(fit_bound(ours) ** 2)
    rms = {k: float(np.sqrt(np.mean(np.sum(np.concatenate(v) ** 2, 1)))) if v else float("nan")
           for k, v in errs.items()}
    crlb, crlb_known, crlb_free = (np.sqrt(np.mean(np.concatenate(crlb_sq), axis=0)) if crlb_sq
                                   else np.full(3, np.nan)).tolist()
    return dict(name=name, rms=rms, crlb=crlb, crlb_known=crlb_known, crlb_free=crlb_free, ids=n_ids,
                missing=ids_missing, inside=int(inside.sum()),
                n=board.n_points, radius=float(np.median(radius[inside])), occluded=int((occluded & inside).sum()),
                occluded_returned=returned, occluded_unflagged=unflagged)


TARGET_VS_OPENCV = 0.5
"""calib's corner RMS <= this times the best OpenCV baseline's."""
TARGET_VS_CRLB = 1.5
"""calib's corner RMS <= this times the bound for its support."""


def verdict(r: dict) -> tuple[float, float, bool]:
    """(calib / best OpenCV baseline, calib / bound, every target met) of one :func:`run_scenario` result."""
    best = min(r["rms"]["opencv"], r["rms"]["opencv+subpix"])
    a, b = r["rms"]["calib"] / best, r["rms"]["calib"] / r["crlb"]
    return a, b, bool(a <= TARGET_VS_OPENCV and b <= TARGET_VS_CRLB and r["missing"] == 0
                      and r["occluded_unflagged"] == 0)


def markdown_rows(results: list[dict], seeds: int) -> str:
    """The ChArUco rows of ``benchmarks/accuracy.py``: one markdown table of :func:`run_scenario` results."""
    lines = [
        f"Targets: calib RMS <= {TARGET_VS_OPENCV} x the best OpenCV baseline (CharucoDetector corners, alone "
        f"and through cornerSubPix 11x11), <= {TARGET_VS_CRLB} x the CRLB for the pixels the fit uses (the "
        "support the markers leave; its four illumination gradients unknowns under the prior of the fit's last "
        "pass; the bound with them known, and free, follows), every id OpenCV finds that no occluder reaches placed by calib, and no "
        "occluded corner returned by calib off by more than 3x its sigma.  "
        f"Seeds 0..{seeds - 1}; `uv run python benchmarks/accuracy_charuco.py --seeds {seeds}` prints the same.",
        "",
        "| scenario | ids OpenCV / calib | OpenCV (px) | +cornerSubPix (px) | calib (px) | CRLB (px) | "
        "calib / OpenCV | calib / CRLB | CRLB, gradients known / free (px) | "
        "occluded: returned OpenCV / calib (off > 3 sigma) | targets |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        a, b, ok = verdict(r)
        hidden = (f"{r['occluded']}: {r['occluded_returned']['opencv']} / {r['occluded_returned']['calib']} "
                  f"({r['occluded_unflagged']})" if r["occluded"] else "")
        lines.append(f"| {r['name']} | {r['ids']['opencv']} / {r['ids']['calib']} | {r['rms']['opencv']:.4f} | "
                     f"{r['rms']['opencv+subpix']:.4f} | {r['rms']['calib']:.4f} | {r['crlb']:.4f} | {a:.2f} | "
                     f"{b:.2f} | {r['crlb_known']:.4f} / {r['crlb_free']:.4f} | {hidden} | {'PASS' if ok else 'FAIL'}"
                     + (f" ({r['missing']} of OpenCV's ids not placed)" if r["missing"] else "") + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from calib.synth.charuco import CHARUCO_SCENARIOS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=list(CHARUCO_SCENARIOS), choices=list(CHARUCO_SCENARIOS))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jpeg", type=int, default=None, metavar="QUALITY",
                    help="JPEG-compress every image at this quality (the real photos: 75)")
    args = ap.parse_args(argv)
    print(f"{'scenario':16s} {'ids cv/calib':>13s} {'in img':>6s} {'r px':>5s} {'opencv':>7s} {'+subpix':>7s} "
          f"{'calib':>7s} {'CRLB':>7s} {'c/best':>6s} {'c/CRLB':>6s} {'known':>7s} {'free':>7s}  targets")
    all_ok = True
    for name in args.scenarios:
        r = run_scenario(name, args.seeds, args.jpeg)
        a, b, ok = verdict(r)
        all_ok &= ok
        print(f"{name:16s} {r['ids']['opencv']:6d}/{r['ids']['calib']:<6d} {r['inside']:6d} {r['radius']:5.1f} "
              f"{r['rms']['opencv']:7.4f} {r['rms']['opencv+subpix']:7.4f} {r['rms']['calib']:7.4f} "
              f"{r['crlb']:7.4f} {a:6.2f} {b:6.2f} {r['crlb_known']:7.4f} {r['crlb_free']:7.4f}  "
              f"{'met' if ok else 'NOT MET'}"
              + (f" ({r['missing']} of OpenCV's ids not placed)" if r["missing"] else "")
              + (f" (occluded {r['occluded']}: returned by OpenCV {r['occluded_returned']['opencv']}, by calib "
                 f"{r['occluded_returned']['calib']}, {r['occluded_unflagged']} of those off by > 3 sigma)"
                 if r["occluded"] else ""))
    print(f"all ChArUco targets met: {'yes' if all_ok else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
