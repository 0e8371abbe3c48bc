"""The area-integrated renderer: a checkerboard photo with exact ground truth.

:func:`render_board` simulates the image of a planar checkerboard seen
through an OpenCV camera (pinhole ``K`` and OpenCV distortion coefficients),
with the physical order of image formation::

    scene radiance -> optical Gaussian blur -> pixel area (box) integration
                   -> illumination gain -> additive Gaussian noise -> quantisation

and returns the exact inner-corner positions (``cv2.projectPoints`` of the
object points) with the image, as a :class:`SyntheticImage`.  The noise-free
image is computed to about 1e-6 of the contrast (see :func:`render_board`,
Notes): ``_Scene`` is the board's radiance in the board frame, ``_Renderer``
the tiled, block-classified evaluation of the pre-blurred scene at the
sub-samples and the separable blur + pixel-box kernel.

Conventions
-----------
- Pixel coordinates are (x, y), x to the right, y down; integer values are
  pixel *centres*, so pixel ``(0, 0)`` covers ``[-0.5, 0.5]^2`` (OpenCV).
  Images are (H, W) arrays indexed ``[y, x]``.
- Board points ``(u, v)`` are in the board frame (plane z = 0), board units.
- Poses are ``rt_cam_board`` (``p_cam = R(rvec) @ p_board + tvec``).
- Grey levels are in 8-bit units; 16-bit images are the same levels times 257.

Layering: above :mod:`calib.synth.camera` and :mod:`calib.synth.board`
(:mod:`calib.synth.poses` only for :func:`render_board`'s example).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import special

from calib.synth.board import Board
from calib.synth.camera import Camera, _View, project_points
from calib.synth.poses import pose_looking_at  # noqa: F401  (used by render_board's example)

__all__ = [
    "SyntheticImage",
    "choose_supersample",
    "illumination_gain",
    "render_board",
]

_TAU_REACH = 8.5  # a step pre-blurred by G_tau is 0 / 1 to < 1e-17 beyond 8.5 tau
_KERNEL_REACH = 7.5  # truncation of the blur kernel, in sigmas (tail mass < 1e-13)
_BLOCK = 4  # output pixels per side of a classification block
_TILE = 256  # output pixels per side of a render tile


# --------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------


class _Scene:
    """The board's piecewise-constant radiance in the board frame.

    The radiance is constant on the cells of the rectangular grid of lines
    ``u = U[a]`` and ``v = V[b]`` (square edges and the margin's outer
    edge), so near any junction ``(U[a], V[b])`` it is exactly

        c00 + (c10 - c00) H(u - U) + (c01 - c00) H(v - V) + d11 H(u - U) H(v - V)

    with ``cij`` the levels of the four cells around the junction and
    ``d11 = c11 - c10 - c01 + c00``.  ``table[a, b]`` holds
    ``(c00, c10, c01, c11)``.
    """

    def __init__(self, board: Board, black: float, white: float, background: float):
        cols, rows = board.pattern_size
        s = board.square_size
        m = board.margin * s
        self.s, self.cols, self.rows = s, cols, rows
        self.black, self.white, self.background = black, white, background
        self.u_lo, self.u_hi = -s - m, cols * s + m
        self.v_lo, self.v_hi = -s - m, rows * s + m
        self.U = np.unique(np.concatenate([[-s - m, cols * s + m], s * np.arange(-1, cols + 1)]))
        self.V = np.unique(np.concatenate([[-s - m, rows * s + m], s * np.arange(-1, rows + 1)]))
        spacing = min(np.diff(self.U).min(), np.diff(self.V).min())
        eps = 1e-6 * spacing
        Ug, Vg = np.meshgrid(self.U, self.V, indexing="ij")
        self.table = np.stack(
            [
                self.level(Ug - eps, Vg - eps),
                self.level(Ug + eps, Vg - eps),
                self.level(Ug - eps, Vg + eps),
                self.level(Ug + eps, Vg + eps),
            ],
            axis=-1,
        )

    def level(self, u, v):
        """Radiance (8-bit grey level) at board points (u, v)."""
        s = self.s
        in_margin = (u >= self.u_lo) & (u <= self.u_hi) & (v >= self.v_lo) & (v <= self.v_hi)
        in_squares = (u >= -s) & (u <= self.cols * s) & (v >= -s) & (v <= self.rows * s)
        with np.errstate(invalid="ignore"):
            a = np.floor(u / s)
            b = np.floor(v / s)
            black = np.mod(a + b, 2.0) == 0.0  # square (a + 1, b + 1): black when a + b is even
        out = np.where(in_margin, self.white, self.background)
        return np.where(in_squares & black, self.black, out)

    @staticmethod
    def nearest(lines, x):
        """Index of the line value nearest to each x (lines sorted)."""
        i = np.clip(np.searchsorted(lines, x), 1, len(lines) - 1)
        lo, hi = i - 1, i
        with np.errstate(invalid="ignore"):
            take_hi = np.abs(lines[hi] - x) < np.abs(x - lines[lo])
        near = np.where(take_hi, hi, lo)
        return near


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _bvn_cdf(h, k, rho):
    """Standard bivariate normal CDF P(X < h, Y < k), corr(X, Y) = rho, via Owen's T."""
    h = np.where(h == 0.0, 1e-15, h)
    k = np.where(k == 0.0, 1e-15, k)
    rho = np.clip(rho, -1.0 + 1e-12, 1.0 - 1e-12)  # parallel edges only in degenerate views
    s = np.sqrt(1.0 - rho * rho)
    a_h = (k - rho * h) / (h * s)
    a_k = (h - rho * k) / (k * s)
    out = 0.5 * (special.ndtr(h) + special.ndtr(k)) - special.owens_t(h, a_h) - special.owens_t(k, a_k)
    return out - np.where(h * k < 0.0, 0.5, 0.0)


def choose_supersample(blur_sigma: float) -> int:
    """Default sub-samples per pixel side for a blur, ``max(4, ceil(3 / blur_sigma))``.

    Parameters
    ----------
    blur_sigma : float
        Optical blur, pixels; > 0.

    Returns
    -------
    int
        k such that the sample spacing ``1 / k`` is at most a third of the
        blur (``blur_sigma * k >= 3``) and at least 4 samples per side; with
        the renderer's pre-filter (see :func:`render_board`, Notes) the
        discretisation error is then below ~1e-7 of the contrast.

    Examples
    --------
    >>> choose_supersample(1.0), choose_supersample(0.5), choose_supersample(2.0)
    (4, 6, 4)
    """
    if not (math.isfinite(blur_sigma) and blur_sigma > 0):
        raise ValueError(f"blur_sigma must be > 0 pixels to choose a supersampling; got {blur_sigma!r}")
    return max(4, math.ceil(3.0 / blur_sigma - 1e-9))


class _Renderer:
    """Noise-free rendering of one view (see render_board, Notes).

    Work is organised in blocks of ``_BLOCK x _BLOCK`` output pixels: the
    exact map and local model are evaluated at every block centre; a block
    whose centre is farther than ``B / sqrt(2) + reach + block_slack_px``
    from every line that changes the level is constant.  In the other
    ("band") blocks each sample's distances to the lines are predicted by a
    second-order expansion about the block centre; samples predicted
    farther than ``reach + sample_slack_px`` from every line take the level
    there, the others are evaluated exactly.
    """

    def __init__(self, view: _View, scene: _Scene, blur_sigma: float, k: int, *,
                 block_slack_px: float = 1.0, sample_slack_px: float = 0.3):
        self.view, self.scene, self.k = view, scene, k
        self.h = 1.0 / k  # sample spacing, output pixels
        if blur_sigma > 0:
            self.tau = min(self.h, blur_sigma / 2.0)  # analytic pre-blur of the samples
            self.sigma_rest = math.sqrt(blur_sigma**2 - self.tau**2)
        else:
            self.tau = 0.5 * self.h
            self.sigma_rest = 0.0
        self.reach = _TAU_REACH * self.tau  # samples farther than this from a line are exact constants
        self.halo = math.ceil(_KERNEL_REACH * self.sigma_rest + 1.0)  # kernel half-width, output pixels
        self.pad = _BLOCK * math.ceil(self.halo / _BLOCK)
        self.block_slack_px = block_slack_px
        self.sample_slack_px = sample_slack_px
        self._kernels: NDArray[np.float64] | None = None

    # --- exact map and local junction model ---

    def _local(self, qx, qy, x0=None, y0=None, *, far_squares: float = 1.0):
        """Exact board map and the junction model at pixels (any array shape).

        Points more than ``far_squares`` squares outside the outermost lines
        count as far from every line: there the first-order distance
        ``(u - U) / |grad u|`` is not a distance (near the plane's horizon
        both terms diverge and their ratio does not).
        """
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # invalid points are masked by ok
            return self._local_unchecked(qx, qy, x0, y0, far_squares)

    def _local_unchecked(self, qx, qy, x0, y0, far_squares):
        view, scene = self.view, self.scene
        u, v, xn, yn, ok, jac = view.to_board(qx, qy, x0, y0)
        if jac is not None:  # identity where the inverse failed (those points are masked anyway)
            jac = tuple(np.where(ok, j, float(i in (0, 3))) for i, j in enumerate(jac))
        (gux, guy, gvx, gvy), jinv = view.grad_board(np.where(ok, u, 0.0), np.where(ok, v, 0.0), jac)
        norm_u = np.hypot(gux, guy)
        norm_v = np.hypot(gvx, gvy)
        a = scene.nearest(scene.U, u)
        b = scene.nearest(scene.V, v)
        far = far_squares * scene.s
        with np.errstate(invalid="ignore"):
            d_u = (u - scene.U[a]) / norm_u  # signed distance to the nearest u-line, pixels
            d_v = (v - scene.V[b]) / norm_v
            d_u = np.where((u < scene.U[0] - far) | (u > scene.U[-1] + far), np.copysign(np.inf, d_u), d_u)
            d_v = np.where((v < scene.V[0] - far) | (v > scene.V[-1] + far), np.copysign(np.inf, d_v), d_v)
        colours = scene.table[a, b]  # (..., 4): c00 c10 c01 c11
        colours = np.where(ok[..., None], colours, scene.background)
        rho = (gux * gvx + guy * gvy) / (norm_u * norm_v)
        return dict(u=u, v=v, xn=xn, yn=yn, ok=ok, a=a, b=b, d_u=np.where(ok, d_u, np.inf),
                    d_v=np.where(ok, d_v, np.inf), norm_u=norm_u, norm_v=norm_v, colours=colours, rho=rho,
                    jinv=jinv, grad=(gux, guy, gvx, gvy))

    @staticmethod
    def _hessians(grad, ok, spacing: float):
        """Hessians of u and v by central differences of their exact gradients on a 2-D grid.

        Returns ``((uxx, uxy, uyy), (vxx, vxy, vyy))``, zero where a grid
        neighbour is invalid (only beyond the board plane's horizon).
        """
        bad = ~ok
        for axis in (0, 1):
            bad = bad | np.roll(~ok, 1, axis) | np.roll(~ok, -1, axis)
        out = []
        for gx, gy in (grad[:2], grad[2:]):
            gx = np.where(ok, gx, 0.0)
            gy = np.where(ok, gy, 0.0)
            hxx = np.gradient(gx, spacing, axis=1)
            hxy = 0.5 * (np.gradient(gx, spacing, axis=0) + np.gradient(gy, spacing, axis=1))
            hyy = np.gradient(gy, spacing, axis=0)
            out.append(tuple(np.where(bad | ~np.isfinite(hh), 0.0, hh) for hh in (hxx, hxy, hyy)))
        return tuple(out)

    def _curved_distance(self, d, gx, gy, norm, hess):
        """Second-order effective distance of a sample to a curved edge, pixels.

        For ``w = u - U`` with gradient ``g`` and Hessian ``H`` (image
        coordinates), ``P(w(q + tau Z) > 0)``, Z standard normal in 2-D, is
        to second order in tau ``Phi(d_eff / tau)`` with

            d_eff = d + (H_nn d^2 + H_tt tau^2) / (2 |g|),   d = w / |g|,

        ``n = g / |g|`` the unit normal and ``t`` the tangent: the ``H_nn``
        term turns the first-order distance into the true one, the ``H_tt``
        term is the edge's curvature seen through the pre-blur.
        """
        hxx, hxy, hyy = hess
        nx, ny = gx / norm, gy / norm
        h_nn = nx * nx * hxx + 2.0 * nx * ny * hxy + ny * ny * hyy
        h_tt = ny * ny * hxx - 2.0 * nx * ny * hxy + nx * nx * hyy
        with np.errstate(invalid="ignore", over="ignore"):
            corr = (h_nn * d * d + h_tt * self.tau**2) / (2.0 * norm)
        active = (np.abs(d) < self.reach + 1.0) & np.isfinite(corr)
        out = np.array(d, dtype=np.float64)
        out[active] += corr[active]
        return out

    def _values(self, loc, hess_u, hess_v):
        """Scene pre-blurred by the isotropic Gaussian G_tau, from the local model."""
        c00, c10, c01, c11 = np.moveaxis(loc["colours"], -1, 0)
        gux, guy, gvx, gvy = loc["grad"]
        tau = self.tau
        hu = self._curved_distance(loc["d_u"], gux, guy, loc["norm_u"], hess_u) / tau
        hv = self._curved_distance(loc["d_v"], gvx, gvy, loc["norm_v"], hess_v) / tau
        phi_u = special.ndtr(hu)
        phi_v = special.ndtr(hv)
        d11 = c11 - c10 - c01 + c00
        both = phi_u * phi_v
        corner = (d11 != 0.0) & (np.abs(hu) < _TAU_REACH) & (np.abs(hv) < _TAU_REACH)
        if np.any(corner):
            both[corner] = _bvn_cdf(hu[corner], hv[corner], loc["rho"][corner])
        self._check_isolated(loc)
        return c00 + (c10 - c00) * phi_u + (c01 - c00) * phi_v + d11 * both

    def _check_isolated(self, loc):
        """Raise when a second line that changes the level is within reach (local model invalid)."""
        scene = self.scene
        eps = 1e-6 * scene.s
        loc = {key: np.ravel(loc[key]) for key in ("u", "v", "d_u", "d_v", "a", "b", "norm_u", "norm_v")}
        for name, lines, d, idx, norm in (
            ("u", scene.U, loc["d_u"], loc["a"], loc["norm_u"]),
            ("v", scene.V, loc["d_v"], loc["b"], loc["norm_v"]),
        ):
            near = np.nonzero(np.abs(d) < self.reach)[0]
            if near.size == 0:
                continue
            # the neighbouring line on the far side of the point from its nearest line
            nb = idx[near] + np.where(d[near] > 0, 1, -1)
            exists = (nb >= 0) & (nb < len(lines))
            near, nb = near[exists], nb[exists]
            gap_px = np.abs(lines[nb] - lines[idx[near]]) / norm[near]
            close = gap_px - np.abs(d[near]) < self.reach
            if not np.any(close):
                continue
            near, nb, gap_px = near[close], nb[close], gap_px[close]
            other = loc["v"][near] if name == "u" else loc["u"][near]
            if name == "u":
                changes = scene.level(lines[nb] - eps, other) != scene.level(lines[nb] + eps, other)
            else:
                changes = scene.level(other, lines[nb] - eps) != scene.level(other, lines[nb] + eps)
            if np.any(changes):
                raise ValueError(
                    f"board edges are only {float(gap_px[changes].min()):.2f} px apart in the image "
                    f"(lines of constant {name}); the renderer needs >= {2 * self.reach:.2f} px: use bigger "
                    "squares in the image, a wider margin, or a larger supersample"
                )

    # --- classification blocks ---

    def classify_blocks(self, x_first: int, y_first: int, nbx: int, nby: int):
        """Local model at the centres of blocks of _BLOCK x _BLOCK output pixels.

        Block (iy, ix) covers pixels x in [x_first + ix B, x_first + (ix + 1) B).
        Returns the ``_local`` dict on the (nby, nbx) grid, with ``level``
        (the level at the centre), ``band`` (True: needs samples) and the
        Hessians ``hess_u``, ``hess_v``.
        """
        B = _BLOCK
        cx = x_first + B * np.arange(nbx) + 0.5 * (B - 1)
        cy = y_first + B * np.arange(nby) + 0.5 * (B - 1)
        qx, qy = np.meshgrid(cx, cy)
        loc = self._local(qx, qy, far_squares=2.0)
        scene = self.scene
        c00, c10, c01, c11 = np.moveaxis(loc["colours"], -1, 0)
        thr = B / math.sqrt(2.0) + self.reach + self.block_slack_px
        near_u = np.abs(loc["d_u"]) < thr
        near_v = np.abs(loc["d_v"]) < thr
        pos_u = loc["d_u"] > 0
        pos_v = loc["d_v"] > 0
        # a line matters if the level changes across it on a side of the other line the block touches
        change_u_lo, change_u_hi = c10 != c00, c11 != c01
        change_v_lo, change_v_hi = c01 != c00, c11 != c10
        rel_u = np.where(near_v, change_u_lo | change_u_hi, np.where(pos_v, change_u_hi, change_u_lo))
        rel_v = np.where(near_u, change_v_lo | change_v_hi, np.where(pos_u, change_v_hi, change_v_lo))
        loc["band"] = (near_u & rel_u) | (near_v & rel_v)
        loc["level"] = np.where(loc["ok"], scene.level(loc["u"], loc["v"]), scene.background)
        loc["hess_u"], loc["hess_v"] = self._hessians(loc["grad"], loc["ok"], float(B))
        return loc

    def band_samples(self, blk, gy, gx, x_first: int, y_first: int):
        """Sample values (n, Bk, Bk) of band blocks (gy, gx) of the block grid ``blk``."""
        B, k = _BLOCK, self.k
        Bk = B * k
        scene = self.scene
        n = gy.size
        off = (np.arange(Bk) + 0.5) / k - 0.5 - 0.5 * (B - 1)  # sample offsets from the block centre
        dx = np.broadcast_to(off[None, None, :], (n, Bk, Bk))
        dy = np.broadcast_to(off[None, :, None], (n, Bk, Bk))

        def at(key):
            return blk[key][gy, gx][:, None, None]

        # second-order prediction of u, v at the samples
        preds = []
        for (gxk, gyk), hess in ((("gux", "guy"), blk["hess_u"]), (("gvx", "gvy"), blk["hess_v"])):
            hxx, hxy, hyy = (hh[gy, gx][:, None, None] for hh in hess)
            preds.append(at(gxk) * dx + at(gyk) * dy + 0.5 * (hxx * dx * dx + 2.0 * hxy * dx * dy + hyy * dy * dy))
        u_pred = at("u") + preds[0]
        v_pred = at("v") + preds[1]
        limit = self.reach + self.sample_slack_px
        near = np.zeros((n, Bk, Bk), bool)
        for lines, idx_key, pred, norm_key in ((scene.U, "a", u_pred, "norm_u"), (scene.V, "b", v_pred, "norm_v")):
            idx = blk[idx_key][gy, gx]
            norm = at(norm_key)
            for step in (-1, 0, 1):
                line = lines[np.clip(idx + step, 0, len(lines) - 1)][:, None, None]
                near |= np.abs(pred - line) < limit * norm
        vals = scene.level(u_pred, v_pred)
        iy_s = np.nonzero(near)
        if iy_s[0].size:
            i_blk = iy_s[0]
            qx = x_first + gx[i_blk] * B + 0.5 * (B - 1) + dx[iy_s]
            qy = y_first + gy[i_blk] * B + 0.5 * (B - 1) + dy[iy_s]
            j00, j01, j10, j11 = (j[gy, gx][i_blk] for j in blk["jinv"])
            x0 = blk["xn"][gy, gx][i_blk] + j00 * dx[iy_s] + j01 * dy[iy_s]
            y0 = blk["yn"][gy, gx][i_blk] + j10 * dx[iy_s] + j11 * dy[iy_s]
            loc = self._local(qx, qy, x0, y0)
            hess_u = tuple(hh[gy, gx][i_blk] for hh in blk["hess_u"])
            hess_v = tuple(hh[gy, gx][i_blk] for hh in blk["hess_v"])
            vals[iy_s] = self._values(loc, hess_u, hess_v)
        return vals

    # --- separable blur + box kernel ---

    def phase_kernels(self) -> NDArray[np.float64]:
        """(k, 2 T + 1) blur+box kernel per sample phase, summing to 1 over all phases.

        Sample phase j of pixel ``p + t`` sits at ``p + t + c_j``,
        ``c_j = (j + 0.5) / k - 0.5``; its weight in output pixel p is
        ``K(t + c_j)``, ``K(x) = Phi((x + 1/2) / sigma') - Phi((x - 1/2) / sigma')``
        (the Gaussian convolved with the unit box), entry ``t + T``.
        """
        if self._kernels is None:
            k, T = self.k, self.halo
            c = (np.arange(k) + 0.5) / k - 0.5
            x = np.arange(-T, T + 1)[None, :] + c[:, None]
            if self.sigma_rest > 0:
                s = self.sigma_rest
                w = special.ndtr((x + 0.5) / s) - special.ndtr((x - 0.5) / s)
                w[np.abs(x) > 0.5 + _KERNEL_REACH * s] = 0.0
            else:
                w = (np.abs(x) < 0.5).astype(np.float64)
            self._kernels = w / w.sum()
        return self._kernels

    def _blur_box(self, a: NDArray[np.float64], th: int, tw: int) -> NDArray[np.float64]:
        """Output pixels (th, tw) from samples ``a`` of the tile plus its pad, separably.

        Each axis is a sum over the k sample phases of a (2 T + 1)-tap
        correlation at output resolution (a decimating convolution).
        """
        k, pad, T = self.k, self.pad, self.halo
        kern = self.phase_kernels()
        n_rows = (th + 2 * pad) * k
        n_cols = tw + 2 * pad
        a = a[:n_rows, : n_cols * k]
        rows = np.zeros((n_rows, n_cols))
        for j in range(k):
            rows += cv2.filter2D(np.ascontiguousarray(a[:, j::k]), -1, kern[j][None, :], anchor=(T, 0),
                                 borderType=cv2.BORDER_REFLECT)
        rows = np.ascontiguousarray(rows[:, pad : pad + tw])
        out = np.zeros((th + 2 * pad, tw))
        for j in range(k):
            out += cv2.filter2D(np.ascontiguousarray(rows[j::k]), -1, kern[j][:, None], anchor=(0, T),
                                borderType=cv2.BORDER_REFLECT)
        return out[pad : pad + th]

    def render(self) -> NDArray[np.float64]:
        """Noise-free, gain-free image (H, W) float64, 8-bit grey levels."""
        width, height = self.view.camera.image_size
        B, k, pad = _BLOCK, self.k, self.pad
        Bk = B * k
        nbx_all = math.ceil(width / B) + 2 * pad // B
        nby_all = math.ceil(height / B) + 2 * pad // B  # global block (iy, ix) starts at pixel (iy B - pad, ix B - pad)
        out = np.empty((height, width))
        for ty0 in range(0, height, _TILE):
            th = min(_TILE, height - ty0)
            by0 = ty0 // B
            by1 = (ty0 + th + 2 * pad + B - 1) // B
            # the strip of blocks under this row of tiles, one more block row each side so that the
            # Hessians' central differences are those of the whole grid
            s0, s1 = max(by0 - 1, 0), min(by1 + 1, nby_all)
            y_first = s0 * B - pad
            blk = self.classify_blocks(-pad, y_first, nbx_all, s1 - s0)
            blk["gux"], blk["guy"], blk["gvx"], blk["gvy"] = blk["grad"]
            r0 = by0 - s0
            level = blk["level"][r0 : r0 + by1 - by0]
            band = blk["band"][r0 : r0 + by1 - by0]
            for tx0 in range(0, width, _TILE):
                tw = min(_TILE, width - tx0)
                bx0 = tx0 // B
                bx1 = (tx0 + tw + 2 * pad + B - 1) // B
                lv = level[:, bx0:bx1]
                bd = band[:, bx0:bx1]
                if not bd.any() and np.all(lv == lv.flat[0]):
                    out[ty0 : ty0 + th, tx0 : tx0 + tw] = lv.flat[0]
                    continue
                nby, nbx = lv.shape
                a4 = np.empty((nby, Bk, nbx, Bk))
                a4[...] = lv[:, None, :, None]
                iy, ix = np.nonzero(bd)
                if iy.size:
                    a4[iy, :, ix, :] = self.band_samples(blk, iy + r0, ix + bx0, -pad, y_first)
                out[ty0 : ty0 + th, tx0 : tx0 + tw] = self._blur_box(a4.reshape(nby * Bk, nbx * Bk), th, tw)
        return out


# --------------------------------------------------------------------------------------------
# Public rendering API
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SyntheticImage:
    """A rendered board with its exact ground truth and rendering parameters.

    Attributes
    ----------
    image : (H, W) uint8 or uint16 ndarray
        The simulated photo (16-bit: grey levels times 257).
    image_float : (H, W) float64 ndarray
        The noise-free image before noise and quantisation (illumination
        gain applied), in the units of ``image`` (8-bit levels, or times 257
        for 16-bit).
    corners : (N, 2) float64 ndarray
        Ground-truth inner corners, (x, y) pixels, integer values pixel
        centres: ``cv2.projectPoints(object_points, rvec, tvec, K, dist)``,
        in OpenCV's row-major object-point order.
    object_points : (N, 3) float64 ndarray
        Inner corners in the board frame, board units.
    camera : Camera
    board : Board
    rvec, tvec : (3,) float64 ndarray
        ``rt_cam_board`` (OpenCV convention), tvec in board units.
    blur_sigma : float
        Optical Gaussian blur, output pixels.
    noise_sigma : float
        Additive Gaussian noise, 8-bit grey levels.
    black, white, background : float
        Radiance levels of the black squares, the white squares and margin,
        and the scene beyond the margin, 8-bit grey levels, before the gain.
    illumination : (float, float, float)
        ``(gx, gy, vignetting)`` of :func:`illumination_gain`.
    illumination_gain : (N,) float64 ndarray
        The gain at each ground-truth corner (the local black and white
        levels there are ``black * gain`` and ``white * gain``).
    bit_depth : int
        8 or 16.
    supersample : int
        Samples per pixel side used by the renderer.
    name : str
        Scenario name, or "" for a direct render.
    """

    image: NDArray
    image_float: NDArray[np.float64]
    corners: NDArray[np.float64]
    object_points: NDArray[np.float64]
    camera: Camera
    board: Board
    rvec: NDArray[np.float64]
    tvec: NDArray[np.float64]
    blur_sigma: float
    noise_sigma: float
    black: float
    white: float
    background: float
    illumination: tuple[float, float, float]
    illumination_gain: NDArray[np.float64]
    bit_depth: int
    supersample: int
    name: str = ""

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)`` of inner corners."""
        return self.board.pattern_size


def illumination_gain(x, y, image_size: tuple[int, int], illumination=(0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """Multiplicative gain field of the renderer.

    Parameters
    ----------
    x, y : array_like
        Pixel coordinates (broadcast together).
    image_size : (int, int)
        ``(width, height)`` in pixels.
    illumination : (float, float, float)
        ``(gx, gy, vignetting)``.

    Returns
    -------
    float64 ndarray
        ``1 + gx X + gy Y + vignetting (X^2 + Y^2) / 2`` with
        ``X = (x - (W - 1) / 2) / (W / 2)`` and
        ``Y = (y - (H - 1) / 2) / (H / 2)``, the position relative to the
        image centre in half-widths and half-heights.  So ``gx = 0.3`` is a
        gain rising linearly from 0.7 at the left border to 1.3 at the right
        one (+-30%), and ``vignetting = -0.2`` darkens the image corners by
        20% (the mid-sides by 10%).

    Examples
    --------
    >>> print(illumination_gain([-0.5, 319.5, 639.5], 239.5, (640, 480), (0.3, 0.0, 0.0)))
    [0.7 1.  1.3]
    """
    gx, gy, gv = _check_illumination(illumination)
    w, h = image_size
    X = (np.asarray(x, dtype=np.float64) - 0.5 * (w - 1)) / (0.5 * w)
    Y = (np.asarray(y, dtype=np.float64) - 0.5 * (h - 1)) / (0.5 * h)
    return 1.0 + gx * X + gy * Y + 0.5 * gv * (X * X + Y * Y)


def _check_illumination(illumination) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in illumination)
    except (TypeError, ValueError):
        raise ValueError(f"illumination must be three numbers (gx, gy, vignetting); got {illumination!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"illumination must be three finite numbers (gx, gy, vignetting); got {illumination!r}")
    return vals


def _check_level(value, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a grey level in [0, 255] (8-bit units); got {value!r}") from None
    if not (0.0 <= out <= 255.0):
        raise ValueError(f"{name} must be a grey level in [0, 255] (8-bit units); got {value!r}")
    return out


def render_board(
    camera: Camera,
    rvec,
    tvec,
    board: Board,
    *,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    black: float = 30.0,
    white: float = 220.0,
    background: float | None = None,
    illumination: tuple[float, float, float] = (0.0, 0.0, 0.0),
    bit_depth: int = 8,
    supersample: int | None = None,
    rng: int | np.random.Generator | None = None,
    name: str = "",
) -> SyntheticImage:
    """Render a checkerboard photo with exact ground truth.

    Parameters
    ----------
    camera : Camera
        Intrinsics, distortion and image size.
    rvec, tvec : (3,) array_like
        ``rt_cam_board``: ``p_cam = R(rvec) p_board + tvec`` (tvec in board
        units), as ``cv2.solvePnP`` returns.
    board : Board
        Pattern, square size and white margin.
    blur_sigma : float
        Standard deviation of the isotropic Gaussian optical blur, in output
        pixels; >= 0 (0 needs an explicit ``supersample >= 16``).
    noise_sigma : float
        Standard deviation of the additive Gaussian noise, in 8-bit grey
        levels (times 257 for 16-bit output); >= 0.
    black, white : float
        Radiance of the black squares and of the white squares and margin,
        8-bit grey levels in [0, 255].
    background : float, optional
        Radiance beyond the margin, 8-bit grey levels; default
        ``0.35 * white``.
    illumination : (float, float, float)
        ``(gx, gy, vignetting)`` of the multiplicative gain field
        :func:`illumination_gain`, applied after blur and pixel integration.
        ``(0.3, 0, 0)`` is a +-30% left-to-right gradient.
    bit_depth : {8, 16}
        Output ``uint8``, or ``uint16`` with every level times 257.
    supersample : int, optional
        Samples per output-pixel side, k; default
        :func:`choose_supersample` ``(blur_sigma)`` (4 for blur >= 0.75 px).
    rng : int or numpy.random.Generator, optional
        Noise source: a Generator, or a seed for ``np.random.default_rng``;
        None means seed 0, so renders are reproducible by default.
    name : str
        Label stored in the result.

    Returns
    -------
    SyntheticImage
        The image, its noise-free float version, the ground-truth corners
        (``cv2.projectPoints`` of the object points) and all parameters.

    Raises
    ------
    TypeError
        If `camera` or `board` is not a :class:`Camera` / :class:`Board`.
    ValueError
        On an invalid argument (the message names it), or when two board
        edges come closer than ``17 tau`` pixels in the image (4.25 px for
        k = 4; squares or margin too small for the local model).

    Notes
    -----
    The image is

    .. math:: I(p) = g(p) \\int L(y)\\, (G_\\sigma * \\Pi)(p - y)\\, dy + n

    with ``L`` the radiance seen along each ray (checker, margin,
    background), ``G_sigma`` the optical blur, ``Pi`` the unit pixel box,
    ``g`` the gain field and ``n`` the noise, then rounded and clipped.

    Point-sampling the binary scene and blurring it, the textbook approach,
    snaps every edge to the sample grid (an error of up to ``1 / (2k)``
    pixels on axis-aligned edges).  Instead the blur is split as
    ``G_sigma = G_tau * G_sigma'`` with ``tau = min(1 / k, sigma / 2)`` and
    ``sigma'^2 = sigma^2 - tau^2``:

    1. At ``k x k`` sample points per pixel, at offsets
       ``(j + 0.5) / k - 0.5``, the scene pre-blurred by ``G_tau`` is
       evaluated *analytically*.  Each sample is mapped to the board plane by
       the exact inverse camera model (Newton's method on the OpenCV
       distortion to 1e-10 px, then the ray-plane intersection); near an
       edge the pre-blurred step is ``Phi(d / tau)``, with ``d`` the signed
       distance in pixels to the nearest square edge, from the exact board
       coordinates, the Jacobian of the forward model and a second-order
       term for the edge's curvature and the perspective's non-uniform scale
       (``d + (H_nn d^2 + H_tt tau^2) / (2 |grad u|)``, H the Hessian of the
       board coordinate); near a corner it is the bivariate normal CDF
       ``Phi2(d_u / tau, d_v / tau; rho)`` of the two edges (``rho`` the
       cosine of the angle between their normals, so perspective-skewed
       corners are exact), via Owen's T.
    2. The samples are weighted by the sampled kernel ``(G_sigma' * Pi)``
       (separable: differences of normal CDFs) and summed per output pixel,
       as k phase-wise correlations per axis.

    Both factors of step 2 are smooth, so its Riemann sum is accurate to
    ``exp(-2 pi^2 tau^2 sigma'^2 / ((tau^2 + sigma'^2) h^2))`` of the
    contrast (h = 1/k; ~3e-9 with ``tau = h``).  What remains is the local
    model of step 1 over a few ``tau``, exact to third order in ``tau / R``
    (R the radius of curvature of the edges, or the perspective's scale
    length, in pixels).  Measured: against the closed form of a
    fronto-parallel board the error is < 1e-7 grey levels; on a strongly
    distorted, tilted board k = 4 and k = 8 differ by ~1e-3 grey levels
    (1e-5 px of edge position); a straight-edge fit on such a render puts
    the edge within 1e-6 px of the projected truth once the physical shift
    of a blurred curved edge, ``kappa (sigma^2 + 1/12) / 2`` towards its
    centre of curvature, is allowed for.  That shift is physics and *is*
    reproduced; ``corners`` (``cv2.projectPoints``) are the intersections of
    the edge curves, which is what a perfect detector should return.

    Work is done in tiles of 256 x 256 output pixels plus a halo of
    ``7.5 sigma' + 1`` pixels, on blocks of 4 x 4 pixels: a block whose
    centre is farther than ``8.5 tau`` plus its half-diagonal plus 1 px from
    every edge takes the constant level exactly (no samples), and within the
    other blocks only samples predicted within ``8.5 tau + 0.3`` px of an edge
    are mapped exactly.  Memory stays bounded (~30 MB) for any image size;
    a 5-megapixel board renders in a few seconds.

    With ``blur_sigma = 0`` the result is the pixel-box integral of the
    scene pre-blurred by ``G_tau``, ``tau = 1 / (2k)``: an approximation
    whose edges are smoothed over ``~1 / k`` pixels.

    Examples
    --------
    >>> cam = Camera.from_fov((160, 120), 60.0)
    >>> board = Board((4, 3), 10.0, margin=1.0)
    >>> rvec, tvec = pose_looking_at(board, cam, distance=150.0, tilt_deg=20.0)
    >>> shot = render_board(cam, rvec, tvec, board, noise_sigma=0.0, rng=1)
    >>> shot.image.shape, shot.image.dtype, shot.corners.shape
    ((120, 160), dtype('uint8'), (12, 2))
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a calib.synth.Camera; got {type(camera).__name__}")
    if not isinstance(board, Board):
        raise TypeError(f"board must be a calib.synth.Board; got {type(board).__name__}")
    view = _View(camera, rvec, tvec)
    blur_sigma = float(blur_sigma)
    if not (math.isfinite(blur_sigma) and blur_sigma >= 0):
        raise ValueError(f"blur_sigma must be a finite number >= 0 (pixels); got {blur_sigma!r}")
    noise_sigma = float(noise_sigma)
    if not (math.isfinite(noise_sigma) and noise_sigma >= 0):
        raise ValueError(f"noise_sigma must be a finite number >= 0 (grey levels); got {noise_sigma!r}")
    black = _check_level(black, "black")
    white = _check_level(white, "white")
    background = 0.35 * white if background is None else _check_level(background, "background")
    illumination = _check_illumination(illumination)
    if bit_depth not in (8, 16) or isinstance(bit_depth, bool):
        raise ValueError(f"bit_depth must be 8 or 16; got {bit_depth!r}")
    if supersample is None:
        if blur_sigma == 0:
            raise ValueError("supersample must be given (>= 16) when blur_sigma is 0")
        k = choose_supersample(blur_sigma)
    else:
        if isinstance(supersample, bool) or int(supersample) != supersample or supersample < 1:
            raise ValueError(f"supersample must be an integer >= 1; got {supersample!r}")
        k = int(supersample)
        if blur_sigma == 0 and k < 16:
            raise ValueError(f"supersample must be >= 16 when blur_sigma is 0; got {k}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(0 if rng is None else rng)

    scene = _Scene(board, black, white, background)
    clean = _Renderer(view, scene, blur_sigma, k).render()
    w, h = camera.image_size
    scale = 257.0 if bit_depth == 16 else 1.0
    image_float = clean
    if any(illumination):
        image_float *= illumination_gain(np.arange(w)[None, :], np.arange(h)[:, None], camera.image_size,
                                         illumination)
    if scale != 1.0:
        image_float *= scale
    if noise_sigma > 0:
        noisy = rng.normal(0.0, noise_sigma * scale, image_float.shape)
        noisy += image_float
    else:
        noisy = image_float.copy()
    top = 65535.0 if bit_depth == 16 else 255.0
    np.rint(noisy, out=noisy)
    np.clip(noisy, 0.0, top, out=noisy)
    image = noisy.astype(np.uint16 if bit_depth == 16 else np.uint8)
    del noisy

    p_board = board.object_points
    corners = project_points(p_board, camera, view.rvec, view.tvec)
    gain_c = illumination_gain(corners[:, 0], corners[:, 1], camera.image_size, illumination)
    return SyntheticImage(
        image=image,
        image_float=image_float,
        corners=corners,
        object_points=p_board,
        camera=camera,
        board=board,
        rvec=view.rvec.copy(),
        tvec=view.tvec.copy(),
        blur_sigma=blur_sigma,
        noise_sigma=noise_sigma,
        black=black,
        white=white,
        background=background,
        illumination=illumination,
        illumination_gain=gain_c,
        bit_depth=bit_depth,
        supersample=k,
        name=name,
    )
