"""Are a single camera's reported 1-sigmas honest?  (estimate - truth) / sigma over many synthetic cameras.

For each of ``--seeds`` cameras of the fleet's model
(:mod:`calib.fleet.synthetic`: 640x480, 60 deg, its production spread,
``--views`` views, blur 0.8 px, noise 2 grey levels) this renders the views,
finds the corners with calib's detector (subpixel-edge) and calibrates
them as ``calib run`` does (OpenCV backend, 5 coefficients, default outlier
rejection), then records ``z = (estimate - truth) / sigma`` for fx fy cx cy
k1 k2.  If the sigmas are honest each z is ~N(0, 1): its standard deviation
is ~1 and about 0.27 % of the |z| exceed 3.

To find where an excess comes from, more calibrations of the same
views separate the causes:

``truth+iid``
    The true corners plus i.i.d. Gaussian noise of the detected corners'
    RMS error: tests the covariance formula alone (no detector, no model
    error).
``truth``
    The exact corners without noise: the estimate's error is then only the
    lens-model error (the renderer's camera is the OpenCV 5-coefficient
    model, so this should be ~0).
``truth+shuffled``
    The true corners plus the detector's own errors, shuffled among the
    camera's corners: the same error sizes without their spatial pattern.
``detected``
    The detector's corners (the real case).

and the detected corners' errors against the truth are split into their
per-view mean (a shift common to a view's corners), the rest, and the
RMS that the residuals report (``s``).

Usage::

    uv run python benchmarks/fleet_sigma.py --seeds 150 --jobs 1 --out benchmarks/results/fleet_sigma.md
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import time
from pathlib import Path

import numpy as np

CHECKED = ("fx", "fy", "cx", "cy", "k1", "k2")


def one_camera(seed: int, n_views: int, iid_sigma: float | None = None) -> dict:
    from calib.calibrate import calibrate
    from calib.config import CalibrationConfig
    from calib.detect import detect_corners
    from calib.fleet.synthetic import BLUR_PX, NOISE_LEVELS, make_fleet
    from calib.observations import Board as ObsBoard
    from calib.observations import Observations
    from calib.synth import Board, render_calibration_set

    truth = make_fleet(1, seed=seed)[0]
    board = Board((9, 6), 25.0, margin=1.0)
    views = render_calibration_set(n_views, camera=truth.camera, board=board, seed=seed, blur_sigma=BLUR_PX,
                                   noise_sigma=NOISE_LEVELS, max_tilt_deg=45.0)
    det, sig, true = [], [], []
    for v in views:
        d = detect_corners(v.image, (9, 6))
        if not d.found:
            continue
        det.append(d.corners)
        sig.append(d.sigma_px)
        true.append(v.corners)
    det_a, sig_a, true_a = np.array(det), np.array(sig), np.array(true)
    obs_board = ObsBoard.chessboard((9, 6), 25.0)
    size = truth.camera.image_size
    cfg = CalibrationConfig()
    out: dict = {"seed": seed, "views": len(det)}
    err = det_a - true_a
    ok = np.isfinite(err).all(axis=-1)
    view_mean = np.array([np.nanmean(e[m], axis=0) for e, m in zip(err, ok)])
    out["err_rms_px"] = float(np.sqrt(np.mean(err[ok] ** 2)))
    out["err_view_mean_rms_px"] = float(np.sqrt(np.mean(view_mean ** 2)))
    out["err_rest_rms_px"] = float(np.sqrt(np.mean((err - view_mean[:, None, :])[ok] ** 2)))
    out["sigma_px_rms"] = float(np.sqrt(np.nanmean(sig_a ** 2)))
    rng = np.random.default_rng(10_000 + seed)
    cases = {
        "detected": (det_a, sig_a),
        "truth": (true_a, None),
        "truth+iid": (true_a + rng.normal(0, out["err_rms_px"], true_a.shape), None),
        "truth+shuffled": (true_a + _shuffled(err, ok, rng), None),
    }
    out["arrays"] = {"detected": det_a.tolist(), "true": true_a.tolist(), "sigma_px": sig_a.tolist()}
    t = truth.truth
    for name, (pts, s) in cases.items():
        res = calibrate(Observations.from_arrays(obs_board, pts, sigma_px=s, image_size=size), config=cfg)
        z = {p: (res.value_of(p) - t[p]) / res.param_std[res.param_names.index(p)] for p in CHECKED}
        out[name] = {"z": z, "rms_px": float(res.rms_px),
                     "err": {p: res.value_of(p) - t[p] for p in CHECKED},
                     "std": {p: float(res.param_std[res.param_names.index(p)]) for p in CHECKED}}
    return out


def _shuffled(err, ok, rng):
    """The detected corners' errors, each (dx, dy) moved to a random other corner of the camera: same sizes, no spatial pattern."""
    flat = err[ok]
    out = np.zeros_like(err)
    out[ok] = flat[rng.permutation(len(flat))]
    return out


def _run(seed: int, n_views: int) -> dict:
    try:
        return one_camera(seed, n_views)
    except Exception as exc:  # one bad scene must not stop the study
        return {"seed": seed, "error": f"{type(exc).__name__}: {exc}"}


def summarise(rows: list[dict]) -> list[str]:
    good = [r for r in rows if "error" not in r]
    lines = [f"{len(good)} cameras ({len(rows) - len(good)} failed), {good[0]['views'] if good else 0} views each", ""]
    lines += ["| corners | " + " | ".join(f"std z {p}" for p in CHECKED) + " | mean z fx | |z|>3 of all | "
              "max |z| |", "|---|" + "---|" * (len(CHECKED) + 3)]
    for case in ("detected", "truth+shuffled", "truth+iid", "truth"):
        z = np.array([[r[case]["z"][p] for p in CHECKED] for r in good])
        if case == "truth":
            e = np.array([[r[case]["err"][p] for p in CHECKED] for r in good])
            s = np.array([[r["detected"]["std"][p] for p in CHECKED] for r in good])
            z = e / s  # the model error in units of the detected corners' sigma
        lines.append(f"| {case} | " + " | ".join(f"{v:.2f}" for v in z.std(axis=0)) +
                     f" | {z[:, 0].mean():+.2f} | {np.mean(np.abs(z) > 3) * 100:.1f} % | {np.abs(z).max():.2f} |")
    lines += ["", "(`truth`: the error of the fit to the exact corners, in units of the `detected` sigma: the "
              "lens-model and convention error.  A standard deviation estimated from n cameras is itself "
              f"uncertain by about 1/sqrt(2n) = {1 / np.sqrt(2 * len(good)):.2f}.)", ""]
    lines += ["| corners | cameras with max over the 6 of |z| > 3 | P(all 23 cameras of a fleet within 3 sigma) |",
              "|---|---|---|"]
    for case in ("detected", "truth+shuffled", "truth+iid"):
        worst = np.array([max(abs(r[case]["z"][p]) for p in CHECKED) for r in good])
        f = float(np.mean(worst > 3))
        lines.append(f"| {case} | {100 * f:.1f} % ({int(np.sum(worst > 3))} of {len(good)}) | {(1 - f) ** 23:.2f} |")
    z = np.array([[r["detected"]["z"][p] for p in CHECKED] for r in good])
    corr = np.corrcoef(z.T)
    sim = np.random.default_rng(0).multivariate_normal(np.zeros(len(CHECKED)), corr, 400_000)
    p3 = float(np.mean(np.abs(sim).max(axis=1) > 3))
    lam = 23 * p3
    lines += ["", f"With honest sigmas (six normal z with the correlations of the `detected` z: fx-fy "
                  f"{corr[0, 1]:.2f}, k1-k2 {corr[4, 5]:.2f}, fx-cx {corr[0, 2]:.2f}), a camera has some |z| > 3 with "
                  f"probability **{p3:.4f}**; a fleet of 23 then has none with probability {(1 - p3) ** 23:.2f}, "
                  f"exactly one {lam * (1 - p3) ** 22:.2f}, two or more "
                  f"{1 - (1 - p3) ** 23 - lam * (1 - p3) ** 22:.3f}.", ""]
    e = np.array([[r["err_rms_px"], r["err_view_mean_rms_px"], r["err_rest_rms_px"], r["detected"]["rms_px"],
                   r["sigma_px_rms"]] for r in good])
    lines += ["| corner error vs truth, px (median over cameras) | value |", "|---|---|",
              f"| RMS of detected - true | {np.median(e[:, 0]):.4f} |",
              f"| RMS of the per-view mean (a shift shared by a view's corners) | {np.median(e[:, 1]):.4f} |",
              f"| RMS of the rest | {np.median(e[:, 2]):.4f} |",
              f"| RMS reprojection residual (what the covariance uses) | {np.median(e[:, 3]):.4f} |",
              f"| RMS of the refiner's sigma_px | {np.median(e[:, 4]):.4f} |"]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=150)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None, help="Write (and resume from) the per-camera rows here.")
    ap.add_argument("--out", type=Path, default=None, help="Write the results as Markdown here.")
    args = ap.parse_args()
    from calib.parallel import parallel_map

    rows: list[dict] = []
    if args.json and args.json.exists():
        rows = json.loads(args.json.read_text())
    done = {r["seed"] for r in rows}
    todo = [(s, args.views) for s in range(args.first_seed, args.first_seed + args.seeds) if s not in done]
    t0 = time.process_time()
    for k in range(0, len(todo), 10):
        rows += parallel_map(_run, todo[k:k + 10], jobs=args.jobs, progress=False, desc="camera", unit="camera")
        if args.json:
            args.json.write_text(json.dumps(rows))
    lines = [f"# Honest sigmas? ({datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC)", "",
             f"`uv run python benchmarks/fleet_sigma.py --seeds {args.seeds} --views {args.views}`; "
             f"{os.cpu_count()} CPUs" + (f", CPU time {time.process_time() - t0:.0f} s (this process)" if todo else
                                         f", summarised from {args.json}") + ".", ""]
    lines += summarise(rows)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
