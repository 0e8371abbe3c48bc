"""Step 4 of the paper: the arctangent edge model and its sub-pixel edge (eqs. 7-10)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["ArctanFit", "blur_start", "fit_arctan_compiled", "fit_arctan_edge", "fit_arctan_profiles"]


@dataclass(frozen=True)
class ArctanFit:
    """Result of fitting eq. (7) to one grey-level profile.

    Attributes
    ----------
    a1, a2, a3, a4 : float
        Parameters of ``y = a1 * atan(a2 * x + a3) + a4``.
    edge : float
        Sub-pixel edge position ``x = -a3 / a2`` (eq. 10), in the profile's
        abscissa (samples at x = 1..N).
    rms : float
        RMS residual of the fit, in grey levels.
    converged : bool
        Whether the Levenberg-Marquardt iteration met its tolerance.
    """

    a1: float
    a2: float
    a3: float
    a4: float
    edge: float
    rms: float
    converged: bool


def _initial_guess(y: NDArray, x: NDArray) -> NDArray:
    """Start values for eq. (7) from the profile's range and steepest step."""
    y_lo = y[:, :2].mean(axis=1)
    y_hi = y[:, -2:].mean(axis=1)
    a4 = 0.5 * (y_lo + y_hi)
    a1 = (y_hi - y_lo) / np.pi
    diff = np.abs(np.diff(y, axis=1))
    k = np.argmax(diff, axis=1)
    x_mid = 0.5 * (x[k] + x[k + 1])
    a2 = np.full(len(y), 2.0)
    a3 = -a2 * x_mid
    return np.stack([a1, a2, a3, a4], axis=1)


def blur_start(
    profiles: NDArray, blur: NDArray, x: NDArray | None = None, *, backend: str | None = None
) -> NDArray[np.float64]:
    """Start values for eq. (7) from a known blur: fewer iterations than the paper's start.

    ``a1`` and ``a4`` as the paper's start (the profile's range), ``a2`` the
    slope of an erf edge of Gaussian sigma `blur`: matching the peak slopes,
    ``a1 a2 = pi a1 / (sqrt(2 pi) sigma)``, so ``a2 = sqrt(pi / 2) / sigma``;
    the edge ``-a3 / a2`` at the centroid of the absolute steps between
    neighbouring samples, not at the middle of the steepest one.  On the
    speed and accuracy scenes this takes the fit from 6.3 to 3.7
    iterations per profile, to the same edge within 3e-4 px (99th
    percentile).

    Parameters
    ----------
    profiles : (M, N) ndarray
        Grey values sampled at abscissae `x` (1..N by default), pixels apart.
    blur : (M,) ndarray
        Gaussian blur sigma of each profile's edge, in units of x (pixels).
    x : (N,) ndarray, optional
    backend : {"numba", "numpy"}, optional
        The compiled loop (:func:`calib.refine.arctan_kernel.blur_start`; its
        sums in sample order, so the last bits may differ) or this numpy
        reference; default :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    (M, 4) float64 ndarray
        ``a1, a2, a3, a4``.
    """
    y = np.asarray(profiles, dtype=np.float64)
    x = np.arange(1.0, y.shape[1] + 1.0) if x is None else np.asarray(x, dtype=np.float64)
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    if backend == "numba" and len(y) and y.shape[1] >= 2:
        from calib.refine.arctan_kernel import blur_start as kernel  # here: numba loads on the first fit only

        start: Any = kernel  # a numba dispatcher
        return start(np.ascontiguousarray(x), np.ascontiguousarray(y),
                     np.ascontiguousarray(np.broadcast_to(np.asarray(blur, dtype=np.float64), len(y))))
    params = _initial_guess(y, x)
    step = np.abs(np.diff(y, axis=1))
    total = step.sum(axis=1)
    mid = 0.5 * (x[:-1] + x[1:])
    edge = np.where(total > 0, step @ mid / np.where(total > 0, total, 1.0), 0.5 * (x[0] + x[-1]))
    params[:, 1] = np.sqrt(np.pi / 2.0) / np.asarray(blur, dtype=np.float64)
    params[:, 2] = -params[:, 1] * edge
    return params


def _model_and_jacobian(params: NDArray, x: NDArray) -> tuple[NDArray, NDArray]:
    a1, a2, a3, a4 = (params[:, i : i + 1] for i in range(4))
    u = a2 * x + a3
    at = np.arctan(u)
    du = a1 / (1.0 + u * u)
    jac = np.stack([at, du * x, du, np.ones_like(u)], axis=-1)
    return a1 * at + a4, jac


ARCTAN_MAX_ITER = 30
"""Levenberg-Marquardt iterations of an arctan profile fit at most (eq. 7)."""


def fit_arctan_profiles(
    profiles: NDArray,
    x: NDArray | None = None,
    *,
    max_iter: int = ARCTAN_MAX_ITER,
    edge_tol: float = 1e-4,
    start: NDArray | None = None,
    backend: str | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Least-squares fit of eq. (7) to many profiles at once (Levenberg-Marquardt).

    Parameters
    ----------
    profiles : (M, N) ndarray
        Grey values sampled at abscissae `x`.
    x : (N,) ndarray, optional
        Sample abscissae; defaults to the paper's 1..N.
    max_iter : int
        Maximum number of iterations.
    edge_tol : float
        A profile has converged when an accepted step moves its edge
        position ``-a3/a2`` by less than this, in units of x (pixels).
    start : (M, 4) ndarray, optional
        Start values ``a1, a2, a3, a4`` (e.g. :func:`blur_start`); default
        the paper's, from the profile's range and its steepest step.
    backend : {"numba", "numpy"}, optional
        The compiled iteration (:mod:`calib.refine.arctan_kernel`) or this
        numpy reference (the same iteration); default
        :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    params : (M, 4) float64 ndarray
        ``a1, a2, a3, a4`` per profile.
    rms : (M,) float64 ndarray
        RMS residual per profile, in grey levels.
    converged : (M,) bool ndarray

    Notes
    -----
    The paper (section 1.3) fits eq. (7) by least squares "with Newton's
    method"; we use Gauss-Newton with Levenberg-Marquardt damping, batched
    over all profiles of an image, which is Newton's method on the
    least-squares cost without its second-derivative term and with a
    safeguard for the ill-conditioned 4-parameter/5-sample problem.
    """
    y = np.asarray(profiles, dtype=np.float64)
    if y.ndim != 2 or y.shape[1] < 4:
        raise ValueError(f"profiles must have shape (M, N) with N >= 4; got {y.shape}")
    n = y.shape[1]
    x = np.arange(1.0, n + 1.0) if x is None else np.asarray(x, dtype=np.float64)
    if start is not None:
        start = np.array(start, dtype=np.float64)
        if start.shape != (y.shape[0], 4):
            raise ValueError(f"start must have shape ({y.shape[0]}, 4); got {start.shape}")
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    if backend == "numba" and len(y):
        from calib.refine.chunks import in_chunks

        xs, ys = np.ascontiguousarray(x), np.ascontiguousarray(y)
        return in_chunks(lambda lo, hi: fit_arctan_compiled(xs, ys[lo:hi], None if start is None else start[lo:hi],
                                                            max_iter, edge_tol), len(y), min_rows=128)
    params = _initial_guess(y, x) if start is None else start
    model, jac = _model_and_jacobian(params, x)
    res = model - y
    cost = np.einsum("mn,mn->m", res, res)
    lam = np.full(len(y), 1e-3)
    converged = np.zeros(len(y), dtype=bool)
    eye = np.eye(4)
    active = np.arange(len(y))
    ya, ra, ja = y, res, jac
    for _ in range(max_iter):
        if len(active) == 0:
            break
        jt = ja.transpose(0, 2, 1)
        h = np.matmul(jt, ja)
        g = np.matmul(jt, ra[..., None])[..., 0]
        diag = np.einsum("mii->mi", h)
        damped = h + lam[active, None, None] * (diag[:, :, None] * eye) + 1e-9 * eye
        step = -np.linalg.solve(damped, g[..., None])[..., 0]
        old = params[active]
        trial = old + step
        m_trial, j_trial = _model_and_jacobian(trial, x)
        r_trial = m_trial - ya
        c_trial = np.einsum("mn,mn->m", r_trial, r_trial)
        better = c_trial <= cost[active]
        acc = active[better]
        params[acc] = trial[better]
        cost[acc] = c_trial[better]
        ra = np.where(better[:, None], r_trial, ra)
        ja = np.where(better[:, None, None], j_trial, ja)
        lam[active] = np.where(better, np.maximum(lam[active] / 3.0, 1e-12), lam[active] * 4.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            moved = np.abs(trial[:, 2] / trial[:, 1] - old[:, 2] / old[:, 1])
        done = (better & (moved < edge_tol)) | (lam[active] > 1e8)
        converged[active[done]] = True
        keep = ~done
        active, ya, ra, ja = active[keep], ya[keep], ra[keep], ja[keep]
    rms = np.sqrt(cost / n)
    ok = converged & np.isfinite(params).all(axis=1) & (params[:, 1] != 0)
    return params, rms, ok


def fit_arctan_compiled(x: NDArray, y: NDArray, start: NDArray | None, max_iter: int,
                        edge_tol: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`fit_arctan_profiles` by the compiled kernel on one thread: profiles `y` (M, N) at abscissae `x` (N,).

    `x` and `y` are C-contiguous float64 arrays; `start` is (M, 4) or None
    (the paper's start, :func:`_initial_guess`).  Returns ``params, rms,
    converged`` as :func:`fit_arctan_profiles`.
    """
    from calib.refine.arctan_kernel import arctan_lm, initial_guess, usable  # numba loads on the first fit only

    fit: Any = arctan_lm  # numba dispatchers
    guess: Any = initial_guess
    use: Any = usable
    params, cost, converged = fit(guess(x, y) if start is None else start, x, y, int(max_iter), float(edge_tol))
    return params, np.sqrt(cost / y.shape[1]), use(params, converged)  # numpy's isfinite(...).all(axis=1): 20 us


def fit_arctan_edge(profile: NDArray) -> ArctanFit:
    """Fit ``y = a1 atan(a2 x + a3) + a4`` to one profile sampled at x = 1..N.

    Parameters
    ----------
    profile : (N,) array_like
        Grey values of N >= 4 virtual pixels along the edge normal.

    Returns
    -------
    ArctanFit
        Parameters, the sub-pixel edge ``x = -a3/a2`` (eq. 10: where the
        slope of eq. 8 peaks), RMS residual, convergence flag.

    Examples
    --------
    The normal profile of the paper's Fig. 5 (edge pixel (76, 44)); the paper
    reports x = 3.06 and a4 = 106.3:

    >>> fit = fit_arctan_edge([29.32, 30.00, 97.00, 177.09, 187.60])
    >>> round(fit.edge, 2), round(fit.a4, 1)
    (3.04, 106.4)
    """
    y = np.asarray(profile, dtype=np.float64)
    if y.ndim != 1:
        raise ValueError(f"profile must be one-dimensional; got shape {y.shape}")
    params, rms, ok = fit_arctan_profiles(y[None, :])
    a1, a2, a3, a4 = (float(v) for v in params[0])
    return ArctanFit(a1, a2, a3, a4, -a3 / a2, float(rms[0]), bool(ok[0]))
