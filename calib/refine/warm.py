"""Compile the refiner's kernels once per machine, in one process, before a pool starts.

The numba kernels (``calib/refine/*_kernel.py``, ``calib/_gray_kernel.py``, ``calib/_downscale_kernel.py``) are compiled on their first
call and cached on disk (``__pycache__`` beside them, or under
``NUMBA_CACHE_DIR``).  On a machine whose cache is cold -- a fresh clone, a
new numba, an edited kernel -- every worker of a process pool would compile
the same kernels at the same time, each paying about 20 s of CPU.
:func:`ensure_kernels_compiled` compiles them once in the calling process and
leaves a marker beside the cache, so later calls cost one ``stat``.
"""

from __future__ import annotations

import hashlib
import os
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

__all__ = ["ensure_kernels_compiled", "kernel_cache_marker", "warm_kernels"]

_HERE = Path(__file__).resolve().parent


def kernel_cache_marker() -> Path:
    """The file that says the kernels of this source, numba and Python are compiled and cached.

    Its name is a digest of the kernel modules' source, the erf table that
    the junction kernel holds as a constant, numba's version,
    Python's version and ``NUMBA_CACHE_DIR``: any change of them (numba then
    recompiles) gives another name.  It lies in ``NUMBA_CACHE_DIR`` when that
    is set, else in this package's ``__pycache__`` (numba's default place).
    """
    digest = hashlib.sha256()
    for source in _kernel_sources():
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    from calib.refine.junction import erf_table  # numpy only

    digest.update(erf_table().tobytes())  # a constant of the compiled junction kernel, computed in junction.py
    try:
        numba_version = metadata.version("numba")
    except metadata.PackageNotFoundError:  # pragma: no cover - numba is a dependency
        numba_version = "none"
    cache_dir = os.environ.get("NUMBA_CACHE_DIR", "")
    digest.update(f"{numba_version}|{sys.version}|{cache_dir}".encode())
    folder = Path(cache_dir) if cache_dir else _HERE / "__pycache__"
    return folder / f"calib-kernels-{digest.hexdigest()[:16]}.compiled"


def _kernel_sources() -> list[Path]:
    """The source files of calib's compiled kernels, including the compiled helpers they call."""
    return [*sorted(_HERE.glob("*_kernel.py")), _HERE / "quickselect.py", _HERE.parent / "_gray_kernel.py",
            _HERE.parent / "_downscale_kernel.py"]


def _purge_kernel_caches() -> int:
    """Delete numba's cached machine code of calib's kernels; returns the number of files deleted.

    numba checks the time stamp of the file that defines a kernel, not of
    the compiled functions it calls from other files (``quickselect.py``):
    after such a file changes, a cached kernel would still run the old
    code.  So when the marker of :func:`kernel_cache_marker` is missing (some
    kernel source changed, or a first run), every cached kernel of calib is
    deleted and compiled again.
    """
    stems = tuple(f"{source.stem}." for source in _kernel_sources())
    cache_dir = os.environ.get("NUMBA_CACHE_DIR", "")
    folders = [Path(cache_dir)] if cache_dir else [_HERE / "__pycache__", _HERE.parent / "__pycache__"]
    deleted = 0
    for folder in folders:
        if not folder.is_dir():
            continue
        for path in (folder.rglob("*") if cache_dir else folder.iterdir()):
            if path.suffix in (".nbi", ".nbc") and path.name.startswith(stems):
                try:
                    path.unlink()
                    deleted += 1
                except OSError:  # another process's, or read-only: numba then recompiles or reuses it
                    pass
    return deleted


def _warm_up_view():
    """A small noise-free frontal 4x3 board (200x160 px, 24-px squares) from :func:`calib.synth.render_board`."""
    from calib.synth import Board, Camera, render_board

    camera = Camera(K=[[400.0, 0.0, 99.5], [0.0, 400.0, 79.5], [0.0, 0.0, 1.0]], dist=[], image_size=(200, 160))
    return render_board(camera, np.zeros(3), np.array([-36.0, -24.0, 400.0]), Board((4, 3), 24.0, margin=0.5),
                        blur_sigma=1.0, noise_sigma=0.0)


def warm_kernels() -> None:
    """Refine a small rendered board as 8-bit grey and as colour, convert it to grey and downscale it: every kernel compiles.

    8-bit grey images are read in place (uint8 kernels), colour and float
    images as float64 grey values: both specialisations are compiled.
    """
    import cv2

    from calib._downscale_kernel import area_downscale
    from calib._image import as_gray_uint8
    from calib.refine.corners import refine_corners

    view = _warm_up_view()
    start = view.corners + np.array([0.3, -0.2])
    refine_corners(view.image, start, pattern_size=view.pattern_size)
    colour = cv2.cvtColor(view.image, cv2.COLOR_GRAY2BGR)
    refine_corners(colour, start, pattern_size=view.pattern_size)
    as_gray_uint8(colour)  # the board search's grey conversion of colour photos (calib._gray_kernel)
    area_downscale(view.image[:159, :198], 3)  # the downscaled board search, on a crop (any strides) ...
    area_downscale(np.ascontiguousarray(view.image[:159, :198]), 3)  # ... and on a contiguous image


def ensure_kernels_compiled() -> bool:
    """Compile and cache the kernels here unless this machine has done so already.

    Call it before starting worker processes that refine corners, so the
    workers load the kernels from the cache instead of each compiling them.
    When the marker is missing, calib's cached kernels are deleted first
    (:func:`_purge_kernel_caches`), so that none runs stale code.

    Returns
    -------
    bool
        True if the kernels were compiled (or at least run) now, False if the
        marker said they were cached already.
    """
    marker = kernel_cache_marker()
    if marker.exists():
        return False
    _purge_kernel_caches()
    warm_kernels()
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError:  # a read-only install: numba then caches elsewhere or not at all; warm again next time
        pass
    return True
