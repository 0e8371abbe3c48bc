"""Board geometry: the checkerboard target and its inner-corner object points.

Conventions
-----------
- Board frame: the board plane is z = 0; lengths are in board units (those
  of ``square_size``, e.g. mm).
- Inner corner ``(i_col, i_row)`` is at ``(i_col * square_size,
  i_row * square_size, 0)``; object points are in OpenCV's row-major order,
  ``index = i_row * cols + i_col``.
- ``pattern_size`` is ``(cols, rows)`` of *inner* corners, as OpenCV's
  ``patternSize``; the top-left square is black (see :class:`Board`, Notes).

Layering: the bottom of :mod:`calib.synth`, with :mod:`calib.synth.camera`;
it imports nothing from the package.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib import observations

__all__ = [
    "Board",
    "board_object_points",
]


@dataclass(frozen=True)
class Board:
    """A checkerboard target.

    Parameters
    ----------
    pattern_size : (int, int)
        ``(cols, rows)`` of *inner* corners, as OpenCV's ``patternSize``;
        the board has ``(cols + 1) x (rows + 1)`` squares.
    square_size : float
        Side of a square, in board units (e.g. mm); > 0.
    margin : float
        Width of the white border around the squares, in squares; >= 0.
        OpenCV's detector needs a white border of about one square.

    Notes
    -----
    Square ``(a, b)`` (column a in 0..cols, row b in 0..rows) covers
    ``u in [(a - 1) s, a s]``, ``v in [(b - 1) s, b s]`` in the board frame
    and is black when ``a + b`` is even: the top-left square is black, as on
    OpenCV's printed pattern.  The squares cover
    ``[-s, cols s] x [-s, rows s]``; the white margin extends ``margin * s``
    beyond; beyond that is the background.
    """

    pattern_size: tuple[int, int] = (9, 6)
    square_size: float = 1.0
    margin: float = 1.0

    def __post_init__(self) -> None:
        try:
            cols, rows = (int(v) for v in self.pattern_size)
        except (TypeError, ValueError):
            raise ValueError(f"pattern_size must be two integers (cols, rows); got {self.pattern_size!r}") from None
        if (cols, rows) != tuple(self.pattern_size) or cols < 2 or rows < 2:
            raise ValueError(f"pattern_size must be two integers >= 2 (cols, rows); got {self.pattern_size!r}")
        square = float(self.square_size)
        if not (math.isfinite(square) and square > 0):
            raise ValueError(f"square_size must be a finite number > 0; got {self.square_size!r}")
        margin = float(self.margin)
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0 (in squares); got {self.margin!r}")
        object.__setattr__(self, "pattern_size", (cols, rows))
        object.__setattr__(self, "square_size", square)
        object.__setattr__(self, "margin", margin)

    @property
    def n_corners(self) -> int:
        """Number of inner corners, ``cols * rows``."""
        return self.pattern_size[0] * self.pattern_size[1]

    @property
    def object_points(self) -> NDArray[np.float64]:
        """(N, 3) inner corners in the board frame, OpenCV order."""
        return board_object_points(self.pattern_size, self.square_size)

    @property
    def centre(self) -> NDArray[np.float64]:
        """(3,) centre of the inner-corner grid (= centre of the squares), board units."""
        cols, rows = self.pattern_size
        return np.array([0.5 * (cols - 1), 0.5 * (rows - 1), 0.0]) * self.square_size

    def outline(self, n_per_side: int = 64) -> NDArray[np.float64]:
        """(4 n, 3) points along the outer boundary of the white margin, board units."""
        cols, rows = self.pattern_size
        s = self.square_size
        lo_u, hi_u = -s * (1 + self.margin), s * (cols + self.margin)
        lo_v, hi_v = -s * (1 + self.margin), s * (rows + self.margin)
        t = np.linspace(0.0, 1.0, n_per_side, endpoint=False)
        u = np.concatenate([lo_u + t * (hi_u - lo_u), np.full_like(t, hi_u), hi_u - t * (hi_u - lo_u), np.full_like(t, lo_u)])
        v = np.concatenate([np.full_like(t, lo_v), lo_v + t * (hi_v - lo_v), np.full_like(t, hi_v), hi_v - t * (hi_v - lo_v)])
        return np.stack([u, v, np.zeros_like(u)], axis=1)


def board_object_points(pattern_size: tuple[int, int], square_size: float) -> NDArray[np.float64]:
    """Inner-corner positions in the board frame, in OpenCV order.

    Parameters
    ----------
    pattern_size : (int, int)
        ``(cols, rows)`` of inner corners.
    square_size : float
        Square side, board units.

    Returns
    -------
    (cols * rows, 3) float64 ndarray
        ``p_board[i_row * cols + i_col] = (i_col * s, i_row * s, 0)``.

    Examples
    --------
    >>> board_object_points((3, 2), 10.0)[[0, 1, 3]]
    array([[ 0.,  0.,  0.],
           [10.,  0.,  0.],
           [ 0., 10.,  0.]])
    """
    board = Board(pattern_size, square_size)  # validates the pattern and the square size
    return observations.board_object_points(board.pattern_size, board.square_size)
