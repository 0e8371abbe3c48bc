"""Grid-line curvature of a board partly found (a ChArUco board cut off by the image border).

The rows are quartics, so their curvature changes along them; a line's own
valid corners set its polynomial's degree, and a line of fewer than 3 valid
corners takes the curvature of the nearest measured line.  A whole board
(the default) keeps one degree for the view and zero for short lines.
"""

import numpy as np

from calib.refine.curvature import BORROW_LINES, grid_line_curvature

COLS, ROWS = 9, 7


def _quartic_grid():
    xs = np.arange(COLS) * 30.0
    rows = []
    for r in range(ROWS):
        a = 1e-3 * (1.0 + 0.2 * r)
        rows.append([[x, 40.0 * r + a * (x - 120.0) ** 2 + 2e-8 * (x - 120.0) ** 4] for x in xs])
    return np.array(rows).reshape(-1, 2)


def test_a_short_line_leaves_the_degree_of_the_others():
    grid = _quartic_grid()
    full, _ = grid_line_curvature(grid, (COLS, ROWS))
    valid = np.ones(COLS * ROWS, bool)
    valid[3:COLS] = False  # row 0: 3 corners found
    partial, _ = grid_line_curvature(grid, (COLS, ROWS), valid, partial_board=True)
    rest = slice(COLS, None)
    np.testing.assert_allclose(partial[rest, 0], full[rest, 0], rtol=1e-9, atol=1e-15)
    # and the quartic's curvature does change along a row, so a parabola would not do
    assert np.ptp(full[COLS:2 * COLS, 0]) > 0.2 * np.abs(full[COLS:2 * COLS, 0]).max()


def test_a_line_of_two_corners_takes_the_nearest_measured_lines_curvature():
    grid = _quartic_grid()
    valid = np.ones(COLS * ROWS, bool)
    valid[0:COLS] = False
    valid[[4, 5]] = True  # row 0: 2 corners found, row 1 complete
    kappa, normal = grid_line_curvature(grid, (COLS, ROWS), valid, partial_board=True)
    for c in (4, 5):
        assert kappa[c, 0] == kappa[COLS + c, 0] and kappa[c, 0] != 0.0
        np.testing.assert_array_equal(normal[c, 0], normal[COLS + c, 0])


def test_no_measured_line_near_leaves_zero():
    grid = _quartic_grid()
    valid = np.zeros(COLS * ROWS, bool)
    valid[[4, 5]] = True  # row 0
    valid[(BORROW_LINES + 1) * COLS:] = True  # rows from BORROW_LINES + 1 on
    kappa, _ = grid_line_curvature(grid, (COLS, ROWS), valid, partial_board=True)
    assert kappa[4, 0] == 0.0 and kappa[5, 0] == 0.0
    assert np.all(kappa[(BORROW_LINES + 1) * COLS:, 0] != 0.0)


def test_a_whole_board_keeps_one_degree_for_the_view():
    grid = _quartic_grid()
    valid = np.ones(COLS * ROWS, bool)
    valid[3:COLS] = False  # row 0: 3 corners found, so every row is fitted by a parabola
    shared, _ = grid_line_curvature(grid, (COLS, ROWS), valid)
    full, _ = grid_line_curvature(grid, (COLS, ROWS))
    row1 = slice(COLS, 2 * COLS)
    # row 1 is complete, but a parabola cannot follow the quartic's change of curvature along it
    assert np.abs(shared[row1, 0] - full[row1, 0]).max() > 0.05 * np.abs(full[row1, 0]).max()
    assert np.all(shared[:3, 0] != 0.0)  # the short row itself: a parabola through 3 corners
    two = np.ones(COLS * ROWS, bool)
    two[0:COLS] = False
    two[[4, 5]] = True
    kappa, _ = grid_line_curvature(grid, (COLS, ROWS), two)
    assert kappa[4, 0] == 0.0 and kappa[5, 0] == 0.0
