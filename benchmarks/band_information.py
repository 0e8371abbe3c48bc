"""Fisher information the junction fit gives up by fitting only the inner band (the gap before the plateau).

The junction fit (:func:`calib.refine.junction.select_junction_pixels`) models
in full the pixels within ``band_fit = min(band, fit_sigmas * sigma +
fit_offset)`` of an edge line, sums the plateau beyond ``band = max(1.5, 2.5
sigma) + 1`` and leaves out the pixels in between.  Two tables:

1. One straight edge, area pixel model (the fit's default), continuous in the
   distance s: the fraction of the band's information lost beyond
   ``band_fit``, for the position and angles (density ``(erf(z_+) -
   erf(z_-))^2``, the square of the profile's slope, module docstring B2 of
   :mod:`calib.refine.junction`) and for the blur (density ``(exp(-z_+^2) -
   exp(-z_-^2))^2``, B3), ``z_pm = (s +- 1/2) / (sqrt(2) sigma)``; and the
   width kept, ``band_fit / band``.  These hold with the grey levels known
   (position and blur do not correlate on a band symmetric about the edge);
   table 2 shows that with the fit's unknown illumination gradients they
   are far too hopeful.
2. Whole corners: the Cramér-Rao bound (:func:`calib.crlb.corner_crlb`, area
   model, blur known) for the fit's pixels with the gap and without it
   (:func:`calib.refine.junction.junction_pixels` with ``fit_sigmas`` and
   without), at radius 12 / 30 / 80 px, 4 axis-aligned and 8 random
   geometries each (edge angles, sub-pixel phases): the corner-position
   information lost, ``1 - (bound_without / bound_with)^2``, mean and worst,
   for the pixels of a first pass (no previous fit: the plateau stays in the
   disc; where :func:`calib.refine.corners.refine_corners` uses the gap)
   with the four illumination gradients known, and unknown under the fit's
   own prior (:data:`calib.refine.junction.ILLUMINATION_SLOPE`, as the fit
   has them); and for the pixels of a later pass (the plateau out to 1.5
   radii) under the prior; and the band pixels kept.  Under the prior is the
   fit's case: the left-out pixels pin the gradients, which the plateau
   (small in a first pass, on a sparse grid of stride ``R // 12``) pins only
   loosely, and a gradient trades against the corner.

Usage::

    uv run python benchmarks/band_information.py [--fit-sigmas 2.0] [--fit-offset 0.5] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import quad
from scipy.special import erf

SIGMAS = (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5, 2.0, 2.5, 3.0)


def densities(s: float, sigma: float) -> tuple[float, float]:
    """Fisher information densities of one edge at distance `s` (px): position / angle, and log-blur (unit contrast)."""
    zp, zm = (s + 0.5) / (np.sqrt(2.0) * sigma), (s - 0.5) / (np.sqrt(2.0) * sigma)
    position = (erf(zp) - erf(zm)) ** 2
    blur = (np.sqrt(2.0 / np.pi) * sigma * (np.exp(-zp * zp) - np.exp(-zm * zm))) ** 2
    return float(position), float(blur)


def band(sigma: float) -> float:
    """Where the plateau starts, pixels from the edge line (the selection's default)."""
    return max(1.5, 2.5 * sigma) + 1.0


def lost_fraction(b: float, sigma: float, which: int) -> float:
    """Fraction of the band's information (0: position, 1: blur) beyond distance `b` of the edge."""
    def f(s: float) -> float:
        return densities(s, sigma)[which]

    total = quad(f, 0.0, band(sigma), limit=200, points=[0.5])[0]
    return 1.0 - quad(f, 0.0, min(b, band(sigma)), limit=200, points=[0.5])[0] / total


def edge_table(fit_sigmas: float, fit_offset: float) -> list[str]:
    rows = ["| sigma (px) | band (px) | band_fit (px) | width kept | position info lost | blur info lost |",
            "|---|---|---|---|---|---|"]
    for sigma in SIGMAS:
        b = min(band(sigma), fit_sigmas * sigma + fit_offset)
        rows.append(f"| {sigma:.2f} | {band(sigma):.2f} | {b:.2f} | {b / band(sigma):.2f} | "
                    f"{100 * lost_fraction(b, sigma, 0):.3f} % | {100 * lost_fraction(b, sigma, 1):.2f} % |")
    return rows


def corner_table(fit_sigmas: float, fit_offset: float) -> list[str]:
    from calib.crlb import corner_crlb
    from calib.refine.junction import GAP_MIN_BANDS, ILLUMINATION_SLOPE, junction_pixels, select_junction_pixels

    rng = np.random.default_rng(1)
    rows = ["| radius (px) | sigma (px) | first pass, gradients known: lost, mean | worst | first pass, gradients "
            "under the fit's prior: mean | worst | later pass, under the prior: mean | worst | band pixels kept |",
            "|---|---|---|---|---|---|---|---|---|"]
    n = 12
    for radius in (12.0, 30.0, 80.0):
        for sigma in (0.3, 0.5, 0.8, 1.0, 1.5, 2.0, 3.0):
            if radius < GAP_MIN_BANDS * (max(1.5, 2.5 * sigma) + 1.0):
                continue  # no gap in this window
            size = int(4 * radius) + 20
            gray = np.zeros((size, size))
            centre = size / 2 + rng.uniform(-0.5, 0.5, (n, 2))
            aligned = np.arange(n) < 4
            t1 = np.where(aligned, 0.0, rng.uniform(-0.6, 0.6, n))
            t2 = t1 + np.where(aligned, np.pi / 2, rng.uniform(1.1, 2.0, n))
            theta = np.stack([t1, t2], axis=1)
            sig, rad = np.full(n, sigma), np.full(n, radius)
            kw = dict(low=50.0, high=200.0, blur_sigma=sigma, noise_sigma=2.0, radius=radius, pixel_model="area",
                      subsamples=2, quantization_step=0.0)
            gap_kw = dict(fit_sigmas=fit_sigmas, fit_offset=fit_offset)
            cells = []
            for prior, linear in ((None, None), (ILLUMINATION_SLOPE, None), (ILLUMINATION_SLOPE, np.zeros((n, 6)))):
                whole, fitted = (corner_crlb(centre, t1, t2, gradient_prior=prior, **kw,
                                             pixels=junction_pixels(gray, centre, theta, sig, rad, linear=linear, **k))
                                 for k in ({}, gap_kw))
                lost = 100.0 * (1.0 - (whole / fitted) ** 2)
                cells.append(f"{lost.mean():.2f} % | {lost.max():.2f} %")
            n_whole = select_junction_pixels(gray, centre, theta, sig, rad, backend="numpy").w.sum()
            n_gap = select_junction_pixels(gray, centre, theta, sig, rad, backend="numpy", **gap_kw).w.sum()
            rows.append(f"| {radius:.0f} | {sigma:.1f} | {' | '.join(cells)} | {n_gap / n_whole:.2f} |")
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fit-sigmas", type=float, default=2.0)
    parser.add_argument("--fit-offset", type=float, default=0.5)
    parser.add_argument("--out", type=Path, help="also write the tables to this markdown file")
    args = parser.parse_args(argv)
    from calib.refine.junction import GAP_MIN_BANDS

    rule = f"band_fit = min(band, {args.fit_sigmas:g} sigma + {args.fit_offset:g})"
    lines = [f"# Information lost in the gap: {rule}", "",
             "`uv run python benchmarks/band_information.py"
             f" --fit-sigmas {args.fit_sigmas:g} --fit-offset {args.fit_offset:g}`", "",
             "## One straight edge, area model (fractions of the whole band's information)", "",
             *edge_table(args.fit_sigmas, args.fit_offset), "",
             "## Whole corners: CRLB of the fit's pixels with the gap against without (12 geometries a row; "
             f"no gap below {GAP_MIN_BANDS:g} bands of radius)", "",
             *corner_table(args.fit_sigmas, args.fit_offset)]
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
