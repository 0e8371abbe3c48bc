"""Unit tests of each named step of the sub-pixel-edge method (paper, sections 1-2)."""

import numpy as np
import pytest
from scipy.special import erf

import calib
from calib.refine.arctan import fit_arctan_profiles
from calib.refine.curvature import curvature_per_edge, grid_line_curvature
from calib.refine.intersect import arms_collinear, corner_from_arm_lines, intersect_lines
from calib.refine.lines import fit_lines_tls
from calib.refine.normals import edge_normals_5x5
from calib.refine.orientation import estimate_edge_angles
from calib.refine.profiles import bilinear_interpolate, sample_normal_profiles
from calib.refine.windows import gather_windows

# Paper, Fig. 5: edge pixels (b) and grey values (c) around edge pixel (76, 44).
FIG5_EDGES = np.array(
    [[0, 0, 0, 1, 0], [0, 0, 0, 1, 0], [0, 0, 1, 0, 0], [0, 1, 0, 0, 0], [0, 1, 0, 0, 0]], dtype=bool
)
FIG5_GREY = np.array(
    [
        [24, 25, 25, 49, 155],
        [31, 20, 32, 138, 175],
        [36, 30, 97, 183, 175],
        [35, 58, 181, 181, 191],
        [30, 141, 183, 209, 200],
    ],
    dtype=np.float64,
)


def test_fig5_paper_reproduction():
    """Steps 2-4 on the paper's Fig. 5 give x = 3.06 and a4 = 106.3 (paper's values)."""
    maps = FIG5_EDGES[None, None]
    # Reference normal: towards the bright side (bottom right).
    normals, from_nbhd = edge_normals_5x5(
        maps, np.array([0]), np.array([0]), np.array([2]), np.array([2]), np.array([[1.0, 1.0]])
    )
    assert from_nbhd[0]
    np.testing.assert_allclose(normals[0], np.array([2.0, 1.0]) / np.sqrt(5.0), atol=1e-12)
    profile = sample_normal_profiles(FIG5_GREY, np.array([[2.0, 2.0]]), normals, n_samples=5)[0]
    assert profile[2] == 97.0  # the centre virtual pixel is the edge pixel itself
    fit = calib.fit_arctan_edge(profile)
    assert fit.converged
    assert 3.00 <= fit.edge <= 3.10
    assert fit.a4 == pytest.approx(106.3, abs=0.5)
    assert fit.a1 == pytest.approx(54.5, abs=0.5)  # paper: 56.8 (its fit is not the LS optimum)
    paper_cost = np.sum((56.8 * np.arctan(3.3 * np.arange(1, 6) - 10.1) + 106.3 - profile) ** 2)
    ours = np.sum((fit.a1 * np.arctan(fit.a2 * np.arange(1, 6) + fit.a3) + fit.a4 - profile) ** 2)
    assert ours < paper_cost


def test_bilinear_is_eq6_and_exact_on_planes():
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (6, 7))
    x, y = np.array([2.3, 0.0, 5.99]), np.array([1.7, 4.0, 0.01])
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    i00, i10, i01, i11 = img[y0, x0], img[y0, x0 + 1], img[y0 + 1, x0], img[y0 + 1, x0 + 1]
    eq6 = (i11 + i00 - i10 - i01) * fx * fy + (i10 - i00) * fx + (i01 - i00) * fy + i00
    np.testing.assert_allclose(bilinear_interpolate(img, x, y), eq6, rtol=1e-12)
    yy, xx = np.mgrid[0:6, 0:7]
    plane = 3.0 * xx - 2.0 * yy + 5.0
    np.testing.assert_allclose(bilinear_interpolate(plane, x, y), 3 * x - 2 * y + 5, rtol=1e-12)


def test_sample_normal_profiles_rejects_even_counts():
    with pytest.raises(ValueError, match="n_samples must be an odd integer"):
        sample_normal_profiles(FIG5_GREY, np.zeros((1, 2)), np.ones((1, 2)), n_samples=4)


@pytest.mark.parametrize("edge_at", [2.6, 3.0, 3.37])
def test_arctan_fit_recovers_exact_model(edge_at):
    x = np.arange(1.0, 8.0)
    a2 = 1.7
    y = 60.0 * np.arctan(a2 * x - a2 * edge_at) + 120.0
    params, rms, ok = fit_arctan_profiles(y[None])
    assert ok[0] and rms[0] < 1e-3  # grey levels, of a 190-level step
    assert -params[0, 2] / params[0, 1] == pytest.approx(edge_at, abs=1e-4)


def test_arctan_fit_on_erf_edges_has_small_model_bias():
    """An erf edge (Gaussian blur) is not an arctan: exact when centred on the
    profile, biased towards the centre by < 0.03 px half a sample away.  This
    model error is one reason calib's default goes beyond the edge stage."""
    x = np.arange(1.0, 10.0)
    centres = np.linspace(4.5, 5.5, 11)
    y = 40 + 80 * (1 + erf((x[None] - centres[:, None]) / (np.sqrt(2) * 1.2)))
    params, _, ok = fit_arctan_profiles(y)
    assert ok.all()
    edge = -params[:, 2] / params[:, 1]
    assert edge[5] == pytest.approx(5.0, abs=1e-6)
    np.testing.assert_allclose(edge, centres, atol=0.03)
    assert np.abs(edge - centres).max() > 0.01  # the bias is real, not zero


def test_arctan_edge_guard():
    with pytest.raises(ValueError, match="profile must be one-dimensional"):
        calib.fit_arctan_edge(np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"profiles must have shape \(M, N\)"):
        fit_arctan_profiles(np.zeros((3, 2)))


def test_normals_fall_back_to_reference_for_isolated_pixel():
    maps = np.zeros((1, 1, 5, 5), dtype=bool)
    maps[0, 0, 2, 2] = True
    ref = np.array([[0.6, 0.8]])
    normals, ok = edge_normals_5x5(maps, np.array([0]), np.array([0]), np.array([2]), np.array([2]), ref)
    assert not ok[0]
    np.testing.assert_allclose(normals, ref)


def test_tls_lines_exact_and_robust():
    rng = np.random.default_rng(3)
    t = np.linspace(-10, 10, 40)
    theta = np.deg2rad(33.0)
    pts = np.stack([5 + t * np.cos(theta), 7 + t * np.sin(theta)], 1) + rng.normal(0, 0.01, (40, 2))
    outliers = pts.copy()
    outliers[::10] += np.array([0.0, 3.0])  # 4 stray points
    both = np.concatenate([pts, outliers])
    group = np.repeat([0, 1], 40)
    plain = fit_lines_tls(both, group, 2, robust=False)
    robust = fit_lines_tls(both, group, 2, robust=True)
    n_true = np.array([-np.sin(theta), np.cos(theta)])
    rho_true = n_true @ np.array([5.0, 7.0])
    sign = np.sign(robust.normal @ n_true)
    np.testing.assert_allclose(sign[:, None] * robust.normal, np.tile(n_true, (2, 1)), atol=2e-3)
    np.testing.assert_allclose(sign * robust.rho, rho_true, atol=0.02)
    assert abs(abs(plain.rho[1]) - abs(rho_true)) > 0.1  # the stray points pull plain LS off
    assert (robust.weight[40:][::10] == 0).all()


def _line(theta, through):
    n = np.array([-np.sin(theta), np.cos(theta)])
    return n, n @ through


def test_intersection_forms_of_fig4():
    c = np.array([10.0, 20.0])
    n0, r0 = _line(0.1, c)
    n1, r1 = _line(1.7, c)
    np.testing.assert_allclose(intersect_lines(n0, r0, n1, r1), c, atol=1e-12)
    # Bent edge 1: arms through c +- (0, 0.2) with slightly different angles.
    na, ra = _line(1.68, c + [0.0, 0.2])
    nb, rb = _line(1.72, c - [0.0, 0.2])
    arm_normal = np.array([[[n0, n0], [na, nb]]])
    arm_rho = np.array([[[r0, r0], [ra, rb]]])
    edge_normal = np.array([[n0, n1]])
    edge_rho = np.array([[r0, r1]])
    # Form 1: both straight -> the single intersection.
    corner, form = corner_from_arm_lines(arm_normal, arm_rho, edge_normal, edge_rho, np.array([[True, True]]))
    assert form[0] == 1
    np.testing.assert_allclose(corner[0], c, atol=1e-12)
    # Form 2: edge 0 straight, edge 1 two arms -> midpoint of the two intersections.
    corner, form = corner_from_arm_lines(arm_normal, arm_rho, edge_normal, edge_rho, np.array([[True, False]]))
    p_a = intersect_lines(n0, r0, na, ra)
    p_b = intersect_lines(n0, r0, nb, rb)
    assert form[0] == 2
    np.testing.assert_allclose(corner[0], 0.5 * (p_a + p_b), atol=1e-12)
    # Form 3: four arms -> centroid of four intersections.
    m_a, q_a = _line(0.12, c + [0.1, 0.0])
    m_b, q_b = _line(0.08, c - [0.1, 0.0])
    arm_normal4 = np.array([[[m_a, m_b], [na, nb]]])
    arm_rho4 = np.array([[[q_a, q_b], [ra, rb]]])
    corner, form = corner_from_arm_lines(arm_normal4, arm_rho4, edge_normal, edge_rho, np.array([[False, False]]))
    pts = [intersect_lines(m, q, n_, r_) for m, q in ((m_a, q_a), (m_b, q_b)) for n_, r_ in ((na, ra), (nb, rb))]
    assert form[0] == 3
    np.testing.assert_allclose(corner[0], np.mean(pts, axis=0), atol=1e-12)


def test_arms_collinear_tolerances():
    c = np.array([0.0, 0.0])
    n_a, r_a = _line(0.5, c)
    n_b, r_b = _line(0.5 + np.deg2rad(0.5), c + [0.0, 0.05])
    assert arms_collinear(n_a, r_a, n_b, r_b, c, angle_tol_deg=1.0, offset_tol=0.1)
    assert not arms_collinear(n_a, r_a, n_b, r_b, c, angle_tol_deg=0.2, offset_tol=0.1)
    assert not arms_collinear(n_a, r_a, n_b, r_b, c, angle_tol_deg=1.0, offset_tol=0.01)


def test_edge_angles_of_rotated_junction():
    yy, xx = np.mgrid[0:41, 0:41].astype(float)
    th1, th2 = np.deg2rad(20.0), np.deg2rad(125.0)
    d = np.stack([xx - 20.2, yy - 19.7], -1)
    s1 = d @ np.array([-np.sin(th1), np.cos(th1)])
    s2 = d @ np.array([-np.sin(th2), np.cos(th2)])
    img = 100 + 60 * erf(s1 / 1.5) * erf(s2 / 1.5)
    win = gather_windows(img, np.array([[20.2, 19.7]]), 12)
    theta, strength = estimate_edge_angles(win, np.array([12.0]))
    got = np.sort(np.rad2deg(theta[0]))
    np.testing.assert_allclose(got, [20.0, 125.0], atol=1.5)
    assert strength.min() > 0.005


def test_grid_curvature_of_a_parabola_row():
    cols, rows = 5, 3
    k = 2e-3
    xs = np.arange(cols) * 30.0
    grid = np.array([[[x, 50.0 * r + k * (x - 60.0) ** 2] for x in xs] for r in range(rows)])
    kappa, normal = grid_line_curvature(grid.reshape(-1, 2), (cols, rows))
    # Row curvature is |k| at every corner (the parabola's own coefficient,
    # up to the tilt of the local chord), columns are straight.
    assert np.abs(np.abs(kappa[:, 0]) - k).max() < 2e-4
    assert np.abs(kappa[:, 1]).max() < 1e-12
    theta = np.tile([0.0, np.pi / 2], (cols * rows, 1))
    per_edge = curvature_per_edge(kappa, normal, theta)
    # Junction convention: s = n.d - kappa t^2 with n = (0, 1) for theta = 0:
    # the row bends towards +y, so its edge curvature is +k at the vertex.
    assert per_edge[2, 0] == pytest.approx(k, rel=1e-6)


def test_grid_curvature_leaves_out_invalid_corners():
    cols, rows = 7, 3
    k = 1e-3
    xs = np.arange(cols) * 30.0
    grid = np.array([[[x, 40.0 * r + k * (x - 90.0) ** 2] for x in xs] for r in range(rows)]).reshape(-1, 2)
    clean, _ = grid_line_curvature(grid, (cols, rows))
    spoiled = grid.copy()
    spoiled[cols + 6] += [0.0, 3.0]  # a coarse corner 3 px off at the end of row 1
    valid = np.ones(len(grid), dtype=bool)
    valid[cols + 6] = False
    bad, _ = grid_line_curvature(spoiled, (cols, rows))
    fixed, _ = grid_line_curvature(spoiled, (cols, rows), valid)
    row1 = slice(cols, 2 * cols)
    assert np.abs(bad[row1, 0] - clean[row1, 0]).max() > 1e-3  # the stray corner spoils its row
    np.testing.assert_allclose(fixed[row1, 0], clean[row1, 0], atol=2e-5)


def test_infer_grid_finds_opencv_order_and_rejects_others():
    from calib.refine import infer_grid

    xs, ys = np.meshgrid(np.arange(9) * 30.0, np.arange(6) * 28.0)
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1)
    # Perspective-like stretch and a bend keep it a grid.
    warped = grid + np.stack([0.002 * grid[:, 0] * grid[:, 1], 1e-3 * (grid[:, 0] - 120) ** 2], axis=1)
    assert infer_grid(grid) == (9, 6)
    assert infer_grid(warped) == (9, 6)
    assert infer_grid(grid.reshape(6, 9, 2).transpose(1, 0, 2).reshape(-1, 2)) == (6, 9)
    rng = np.random.default_rng(0)
    assert infer_grid(rng.permutation(grid)) is None
    assert infer_grid(grid[:53]) is None  # 53 = prime: no factorisation
