"""Run configuration: schema, defaults and validation of ``board.yaml`` files.

A configuration is a YAML mapping with four sections, all optional except
``board``::

    board:        # what the camera looked at
      pattern: [9, 6]        # inner corners per row, per column (OpenCV patternSize)
      square_size: 30 mm     # side of one square, with its unit (mm, cm, m, in)
    images:       # how the photos are read
      size_mismatch: error   # error | skip: images whose size differs from the majority
    detector:     # how corners are found
      method: subpixel-edge  # subpixel-edge | paper | opencv | sb | harris
      coarse: classic        # classic | sb: the OpenCV board finder
      half_window: null      # px; null = chosen per corner from the grid spacing
      flags: null            # list of CALIB_CB_* names for the board finder
    calibration:  # how the camera is solved
      backend: opencv        # opencv | mrcal
      model: pinhole         # pinhole | fisheye | LENSMODEL_OPENCV8 | LENSMODEL_SPLINED_...
      coefficients: null     # pinhole: 4, 5, 8, 12 or 14 (default 5; 8 with mrcal)
      fix: []                # OpenCV fix flags, e.g. [zero_tangent, k3]
      min_views: 3
      focal_estimate: null   # px; seed for mrcal (default from OpenCV's initCameraMatrix2D)
      board_warp: true       # mrcal: solve for the board's flatness deviation
      regularization: true   # mrcal: light regularisation of the distortion
      outliers: {enabled: true, corner_threshold: 4.0, view_threshold: 3.0,
                 min_corner_fraction: 0.5, max_iterations: 10}
    output:
      formats: auto          # or a list of opencv-yaml, ros-yaml, cameramodel, corners-vnl, json, report
      camera_name: camera    # ROS camera_info's camera_name

Unknown keys are errors.  Every error is a :class:`calib.errors.ConfigError`
whose message starts with ``file:line:`` (when the value came from a file)
and names the key path, the bad value and what was expected.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from calib.detect import DETECTOR_METHODS
from calib.errors import ConfigError

__all__ = [
    "BACKENDS",
    "BoardConfig",
    "CalibrationConfig",
    "Config",
    "DetectorConfig",
    "ImagesConfig",
    "OUTPUT_FORMATS",
    "OutlierConfig",
    "OutputConfig",
    "PINHOLE_COEFFICIENTS",
    "load_config",
    "parse_config",
    "parse_pattern",
    "parse_square_size",
]

BACKENDS = ("opencv", "mrcal")
PINHOLE_COEFFICIENTS = (4, 5, 8, 12, 14)
MRCAL_OPENCV_COEFFICIENTS = (4, 5, 8, 12)
OUTPUT_FORMATS = ("opencv-yaml", "ros-yaml", "cameramodel", "corners-vnl", "json", "report")
SIZE_MISMATCH = ("error", "skip")
UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}

PINHOLE_FIX = (
    "principal_point",
    "aspect_ratio",
    "zero_tangent",
    "k1",
    "k2",
    "k3",
    "k4",
    "k5",
    "k6",
    "s1s2s3s4",
    "tauxy",
)
FISHEYE_FIX = ("principal_point", "k1", "k2", "k3", "k4")
CB_FLAGS = ("adaptive_thresh", "normalize_image", "filter_quads", "fast_check", "exhaustive", "accuracy",
            "largest", "marker")

_SPLINED_RE = re.compile(r"^LENSMODEL_SPLINED_STEREOGRAPHIC_order=(\d+)_Nx=(\d+)_Ny=(\d+)_fov_x_deg=(\d+)$")
_SQUARE_RE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-z]+)\s*$")


@dataclass(frozen=True)
class BoardConfig:
    """The checkerboard.

    Attributes
    ----------
    pattern : (int, int)
        Inner corners per row and per column, as OpenCV's ``patternSize``.
    square_size : float
        Side of one square, in `unit`.
    unit : str
        Unit of `square_size` (and of the translations written out).
    """

    pattern: tuple[int, int]
    square_size: float
    unit: str = "mm"


@dataclass(frozen=True)
class ImagesConfig:
    """How the image folder is read.

    Attributes
    ----------
    size_mismatch : {"error", "skip"}
        What to do with images whose size differs from the most common one:
        stop with an error naming them, or leave them out (recorded per image).
    """

    size_mismatch: str = "error"


@dataclass(frozen=True)
class DetectorConfig:
    """Corner detection (see :func:`calib.detect.detect_corners`).

    Attributes
    ----------
    method : str
        One of ``calib.detect.DETECTOR_METHODS``.
    coarse : {"classic", "sb"}
        The OpenCV board finder that gives the grid order.
    half_window : int or None
        Half side of the refinement window, in pixels; None = per corner.
    flags : int or None
        ``cv2.CALIB_CB_*`` flags for the board finder; None = OpenCV defaults.
    """

    method: str = "subpixel-edge"
    coarse: str = "classic"
    half_window: int | None = None
    flags: int | None = None


@dataclass(frozen=True)
class OutlierConfig:
    """Iterative rejection of outlier corners and views.

    Attributes
    ----------
    enabled : bool
        Whether to reject anything at all.
    corner_threshold : float
        A corner is an outlier when its residual (in units of its own
        1-sigma, or of the median sigma when unknown) exceeds this many robust
        per-coordinate standard deviations of all residuals.
    view_threshold : float
        A view is rejected when its RMS reprojection error exceeds this many
        times the median view RMS.
    min_corner_fraction : float
        A view is rejected when fewer than this fraction of its corners
        remain inliers.
    max_iterations : int
        Solve-and-reject rounds at most.
    """

    enabled: bool = True
    corner_threshold: float = 4.0
    view_threshold: float = 3.0
    min_corner_fraction: float = 0.5
    max_iterations: int = 10


@dataclass(frozen=True)
class CalibrationConfig:
    """The camera model and the solver.

    Attributes
    ----------
    backend : {"opencv", "mrcal"}
    model : str
        ``"pinhole"`` or ``"fisheye"`` (OpenCV models), or an mrcal
        ``LENSMODEL_...`` name.  With the mrcal backend ``"pinhole"`` with n
        coefficients becomes ``LENSMODEL_OPENCVn``.
    coefficients : int
        Number of OpenCV distortion coefficients (4 for fisheye; 0 for splined).
    fix : tuple of str
        Parameters held fixed (OpenCV backend only).
    min_views : int
        Fewest usable views to calibrate from.
    focal_estimate : float or None
        Focal length seed for mrcal, in pixels.
    board_warp : bool
        mrcal: also solve for the board's deviation from flat.
    regularization : bool
        mrcal: apply its light regularisation in the final solve.
    outliers : OutlierConfig
    """

    backend: str = "opencv"
    model: str = "pinhole"
    coefficients: int = 5
    fix: tuple[str, ...] = ()
    min_views: int = 3
    focal_estimate: float | None = None
    board_warp: bool = True
    regularization: bool = True
    outliers: OutlierConfig = field(default_factory=OutlierConfig)

    @property
    def lensmodel(self) -> str:
        """The mrcal lens model name (``LENSMODEL_OPENCVn`` for pinhole)."""
        if self.model == "pinhole":
            return f"LENSMODEL_OPENCV{self.coefficients}"
        return self.model

    @property
    def is_splined(self) -> bool:
        return self.model.startswith("LENSMODEL_SPLINED")


@dataclass(frozen=True)
class OutputConfig:
    """What is written to the output folder.

    Attributes
    ----------
    formats : tuple of str
        Subset of :data:`OUTPUT_FORMATS`.
    camera_name : str
        ``camera_name`` of the ROS camera_info file.
    """

    formats: tuple[str, ...] = ("opencv-yaml", "corners-vnl", "json", "report")
    camera_name: str = "camera"


@dataclass(frozen=True)
class Config:
    """A validated run configuration (see the module docstring for the schema)."""

    board: BoardConfig
    images: ImagesConfig = field(default_factory=ImagesConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for the run JSON)."""
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------- parsing helpers


class _Where:
    """Turns a key path into a ``file:line: key.path`` message prefix."""

    def __init__(self, source: str | None, lines: Mapping[str, int], origins: Mapping[str, str],
                 context: str = ""):
        self.source = source
        self.lines = lines
        self.origins = origins
        self.context = context  # the overrides in effect, for errors they may have caused

    def error(self, path: str, message: str) -> ConfigError:
        origin = self.origins.get(path)
        if origin is not None:
            return ConfigError(f"{origin}: {path}: {message}")
        if self.context:
            message = f"{message} ({self.context})"
        prefix = ""
        if self.source is not None:
            line = self.lines.get(path)
            if line is None:
                parent = path
                while "." in parent and line is None:
                    parent = parent.rsplit(".", 1)[0]
                    line = self.lines.get(parent)
            prefix = f"{self.source}:{line}: " if line is not None else f"{self.source}: "
        return ConfigError(f"{prefix}{path}: {message}")


def _node_lines(node, prefix: str = "", out: dict[str, int] | None = None) -> dict[str, int]:
    """Map dotted key paths to 1-based line numbers of a composed YAML tree."""
    out = {} if out is None else out
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = str(key_node.value)
            path = f"{prefix}.{key}" if prefix else key
            out[path] = key_node.start_mark.line + 1
            _node_lines(value_node, path, out)
    return out


def _choice(where: _Where, path: str, value, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise where.error(path, f"expected one of {', '.join(choices)}; got {value!r}")
    return value


def _bool(where: _Where, path: str, value) -> bool:
    if not isinstance(value, bool):
        raise where.error(path, f"expected true or false; got {value!r}")
    return value


def _int(where: _Where, path: str, value, *, minimum: int, allow_none: bool = False) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise where.error(path, f"expected an integer >= {minimum}{' or null' if allow_none else ''}; got {value!r}")
    return value


def _float(where: _Where, path: str, value, *, minimum: float, allow_none: bool = False,
           strict: bool = True) -> float | None:
    if value is None and allow_none:
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if ok:
        ok = value > minimum if strict else value >= minimum
    if not ok:
        relation = ">" if strict else ">="
        raise where.error(path, f"expected a number {relation} {minimum}{' or null' if allow_none else ''}; got {value!r}")
    return float(value)


def _section(where: _Where, path: str, value, keys) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise where.error(path, f"expected a mapping with keys {', '.join(keys)}; got {value!r}")
    for key in value:
        if key not in keys:
            raise where.error(f"{path}.{key}", f"unknown key; expected one of {', '.join(keys)}")
    return value


def parse_pattern(value, *, where: _Where | None = None, path: str = "board.pattern") -> tuple[int, int]:
    """Parse a pattern size: ``[9, 6]``, ``(9, 6)`` or ``"9x6"``.

    Returns
    -------
    (cols, rows) : (int, int)
        Inner corners per row and per column.

    Raises
    ------
    ConfigError
        Unless two integers >= 3 (OpenCV's board finder needs more than 2).

    Examples
    --------
    >>> parse_pattern("9x6")
    (9, 6)
    """
    where = where or _Where(None, {}, {})
    parsed = None
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*[xX,]\s*(\d+)\s*", value)
        if m:
            parsed = (int(m.group(1)), int(m.group(2)))
    elif isinstance(value, (list, tuple)) and len(value) == 2 and all(
        isinstance(v, int) and not isinstance(v, bool) for v in value
    ):
        parsed = (int(value[0]), int(value[1]))
    if parsed is None or min(parsed) < 3:
        raise where.error(
            path,
            "expected [cols, rows], the inner corners per row and per column, each >= 3 "
            f"(a board of 10 x 7 squares is [9, 6]); got {value!r}",
        )
    return parsed


def parse_square_size(value, *, where: _Where | None = None, path: str = "board.square_size") -> tuple[float, str]:
    """Parse a length with its unit, like ``"30 mm"`` or ``"0.03m"``.

    Returns
    -------
    (size, unit) : (float, str)
        The number and the unit, one of mm, cm, m, in.

    Examples
    --------
    >>> parse_square_size("30 mm")
    (30.0, 'mm')
    """
    where = where or _Where(None, {}, {})
    m = _SQUARE_RE.match(value) if isinstance(value, str) else None
    if m is None or m.group(2) not in UNITS_TO_MM or float(m.group(1)) <= 0:
        hint = " (a bare number has no unit)" if isinstance(value, (int, float)) else ""
        raise where.error(
            path,
            f"expected a positive length with its unit ({', '.join(UNITS_TO_MM)}), like '30 mm'{hint}; got {value!r}",
        )
    return float(m.group(1)), m.group(2)


def _cb_flags(where: _Where, path: str, value) -> int | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise where.error(path, f"expected a list of board-finder flag names ({', '.join(CB_FLAGS)}); got {value!r}")
    import cv2

    flags = 0
    for name in value:
        if name not in CB_FLAGS:
            raise where.error(path, f"unknown flag {name!r}; expected some of {', '.join(CB_FLAGS)}")
        flags |= int(getattr(cv2, f"CALIB_CB_{name.upper()}"))
    return flags


# --------------------------------------------------------------------------- sections


def _parse_board(where: _Where, raw) -> BoardConfig:
    if raw is None:
        raise where.error("board", "missing; expected a mapping with pattern and square_size")
    raw = _section(where, "board", raw, ("pattern", "square_size"))
    if "pattern" not in raw:
        raise where.error("board.pattern", "missing; expected [cols, rows], the inner corners per row and per column")
    pattern = parse_pattern(raw["pattern"], where=where)
    if "square_size" not in raw:
        raise where.error("board.square_size", "missing; expected a length with its unit, like '30 mm'")
    size, unit = parse_square_size(raw["square_size"], where=where)
    return BoardConfig(pattern=pattern, square_size=size, unit=unit)


def _parse_images(where: _Where, raw) -> ImagesConfig:
    raw = _section(where, "images", raw, ("size_mismatch",))
    return ImagesConfig(
        size_mismatch=_choice(where, "images.size_mismatch", raw.get("size_mismatch", "error"), SIZE_MISMATCH)
    )


def _parse_detector(where: _Where, raw) -> DetectorConfig:
    raw = _section(where, "detector", raw, ("method", "coarse", "half_window", "flags"))
    return DetectorConfig(
        method=_choice(where, "detector.method", raw.get("method", "subpixel-edge"), DETECTOR_METHODS),
        coarse=_choice(where, "detector.coarse", raw.get("coarse", "classic"), ("classic", "sb")),
        half_window=_int(where, "detector.half_window", raw.get("half_window"), minimum=2, allow_none=True),
        flags=_cb_flags(where, "detector.flags", raw.get("flags")),
    )


def _parse_outliers(where: _Where, raw) -> OutlierConfig:
    p = "calibration.outliers"
    raw = _section(where, p, raw, ("enabled", "corner_threshold", "view_threshold", "min_corner_fraction",
                                   "max_iterations"))
    d = OutlierConfig()
    fraction = _float(where, f"{p}.min_corner_fraction", raw.get("min_corner_fraction", d.min_corner_fraction),
                      minimum=0.0, strict=False)
    if fraction > 1.0:
        raise where.error(f"{p}.min_corner_fraction", f"expected a number between 0 and 1; got {fraction!r}")
    return OutlierConfig(
        enabled=_bool(where, f"{p}.enabled", raw.get("enabled", d.enabled)),
        corner_threshold=_float(where, f"{p}.corner_threshold", raw.get("corner_threshold", d.corner_threshold),
                                minimum=1.0),
        view_threshold=_float(where, f"{p}.view_threshold", raw.get("view_threshold", d.view_threshold),
                              minimum=1.0),
        min_corner_fraction=fraction,
        max_iterations=_int(where, f"{p}.max_iterations", raw.get("max_iterations", d.max_iterations), minimum=1),
    )


def _parse_calibration(where: _Where, raw) -> CalibrationConfig:
    p = "calibration"
    raw = _section(where, p, raw, ("backend", "model", "coefficients", "fix", "min_views", "focal_estimate",
                                   "board_warp", "regularization", "outliers"))
    backend = _choice(where, f"{p}.backend", raw.get("backend", "opencv"), BACKENDS)
    model = raw.get("model", "pinhole")
    coefficients = raw.get("coefficients")
    fix = raw.get("fix", [])
    if fix is None:
        fix = []
    if not isinstance(fix, list) or not all(isinstance(v, str) for v in fix):
        raise where.error(f"{p}.fix", f"expected a list of parameter names; got {fix!r}")

    if backend == "opencv":
        model = _choice(where, f"{p}.model", model, ("pinhole", "fisheye"))
    else:
        if not isinstance(model, str) or not (
            model == "pinhole"
            or model in {f"LENSMODEL_OPENCV{n}" for n in MRCAL_OPENCV_COEFFICIENTS}
            or _SPLINED_RE.match(model)
        ):
            raise where.error(
                f"{p}.model",
                "with the mrcal backend, expected pinhole, LENSMODEL_OPENCV4/5/8/12 or "
                "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100 (say); "
                f"got {model!r}",
            )
        if model.startswith("LENSMODEL_OPENCV"):
            implied = int(model.removeprefix("LENSMODEL_OPENCV"))
            if coefficients is not None and coefficients != implied:
                raise where.error(f"{p}.coefficients", f"{model} has {implied} coefficients; got {coefficients!r}")
            model, coefficients = "pinhole", implied
        m = _SPLINED_RE.match(model)
        if m:
            order, nx, ny, fov = (int(g) for g in m.groups())
            if order not in (2, 3) or nx < 2 or ny < 2 or not 0 < fov < 360:
                raise where.error(f"{p}.model", f"expected order 2 or 3, Nx and Ny >= 2 and 0 < fov_x_deg < 360; got {model!r}")
            if coefficients not in (None, 0):
                raise where.error(f"{p}.coefficients", f"a splined model takes no coefficients; got {coefficients!r}")
            coefficients = 0
        if fix:
            raise where.error(f"{p}.fix", f"only the opencv backend can fix parameters; got {fix!r}")

    if model == "pinhole":
        allowed = PINHOLE_COEFFICIENTS if backend == "opencv" else MRCAL_OPENCV_COEFFICIENTS
        if coefficients is None:
            coefficients = 5 if backend == "opencv" else 8
        if isinstance(coefficients, bool) or coefficients not in allowed:
            raise where.error(
                f"{p}.coefficients",
                f"expected one of {', '.join(map(str, allowed))} for the {backend} pinhole model; got {coefficients!r}",
            )
        fix_names = PINHOLE_FIX
    elif model == "fisheye":
        if coefficients not in (None, 4):
            raise where.error(f"{p}.coefficients", f"the fisheye model has 4 coefficients; got {coefficients!r}")
        coefficients = 4
        fix_names = FISHEYE_FIX
    else:
        fix_names = ()
    for name in fix:
        if name not in fix_names:
            raise where.error(f"{p}.fix", f"unknown parameter {name!r} for the {model} model; expected some of "
                                          f"{', '.join(fix_names)}")

    d = CalibrationConfig()
    return CalibrationConfig(
        backend=backend,
        model=model,
        coefficients=int(coefficients),
        fix=tuple(fix),
        min_views=_int(where, f"{p}.min_views", raw.get("min_views", d.min_views), minimum=2),
        focal_estimate=_float(where, f"{p}.focal_estimate", raw.get("focal_estimate"), minimum=0.0, allow_none=True),
        board_warp=_bool(where, f"{p}.board_warp", raw.get("board_warp", d.board_warp)),
        regularization=_bool(where, f"{p}.regularization", raw.get("regularization", d.regularization)),
        outliers=_parse_outliers(where, raw.get("outliers")),
    )


def _parse_output(where: _Where, raw, calibration: CalibrationConfig) -> OutputConfig:
    p = "output"
    raw = _section(where, p, raw, ("formats", "camera_name"))
    formats = raw.get("formats", "auto")
    if formats == "auto":
        formats = (["opencv-yaml"] if not calibration.is_splined else []) + (
            ["cameramodel"] if calibration.backend == "mrcal" else []) + ["corners-vnl", "json", "report"]
    elif not isinstance(formats, list) or not all(isinstance(v, str) and v in OUTPUT_FORMATS for v in formats):
        raise where.error(f"{p}.formats", f"expected auto or a list of {', '.join(OUTPUT_FORMATS)}; got {formats!r}")
    else:
        explicit = f"{p}.formats"
        if calibration.is_splined and ("opencv-yaml" in formats or "ros-yaml" in formats):
            raise where.error(explicit, "a splined model cannot be written as OpenCV or ROS YAML; "
                                        "use cameramodel")
        if "ros-yaml" in formats and (calibration.coefficients in (12, 14)):
            raise where.error(explicit, f"ROS camera_info has no {calibration.coefficients}-coefficient model "
                                        "(plumb_bob has 5, rational_polynomial 8)")
        if "cameramodel" in formats and calibration.model == "fisheye":
            raise where.error(explicit, "mrcal's .cameramodel has no OpenCV fisheye model")
        if "cameramodel" in formats and calibration.coefficients == 14:
            raise where.error(explicit, "mrcal's .cameramodel has no 14-coefficient OpenCV model")
    name = raw.get("camera_name", "camera")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_./-]+", name):
        raise where.error(f"{p}.camera_name", f"expected a name of letters, digits and _ . / -; got {name!r}")
    return OutputConfig(formats=tuple(dict.fromkeys(formats)), camera_name=name)


# --------------------------------------------------------------------------- entry points


def _set_dotted(raw: dict, dotted: str, value) -> None:
    node = raw
    *parents, last = dotted.split(".")
    for key in parents:
        child = node.get(key)
        if not isinstance(child, dict):
            child = {}
            node[key] = child
        node = child
    node[last] = value


def parse_config(
    raw: Mapping | None,
    *,
    overrides: Mapping[str, Any] | None = None,
    source: str | None = None,
    lines: Mapping[str, int] | None = None,
    override_origins: Mapping[str, str] | None = None,
) -> Config:
    """Validate a configuration mapping and fill in the defaults.

    Parameters
    ----------
    raw : mapping or None
        The parsed YAML document.
    overrides : mapping, optional
        Dotted key paths to values that replace the file's, e.g.
        ``{"calibration.backend": "mrcal"}`` (how CLI options win).
        A value of None leaves the key as it is.
    source : str, optional
        File name for messages.
    lines : mapping, optional
        Dotted key path to line number, for messages.
    override_origins : mapping, optional
        Dotted key path to what set it (e.g. ``"--backend"``), for messages.

    Returns
    -------
    Config

    Raises
    ------
    ConfigError
        Naming the key path, the bad value and what is expected.

    Examples
    --------
    >>> cfg = parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}})
    >>> cfg.board.pattern, cfg.calibration.coefficients
    ((9, 6), 5)
    """
    origins = dict(override_origins or {})
    where = _Where(source, dict(lines or {}), origins)
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise where.error("(top level)", f"expected a mapping with keys board, images, detector, calibration, output; got {raw!r}")
    raw = _deepcopy(raw)
    applied = []
    for dotted, value in (overrides or {}).items():
        if value is not None:
            _set_dotted(raw, dotted, value)
            origins.setdefault(dotted, "command line")
            shown = " ".join(map(str, value)) if isinstance(value, (list, tuple)) else value
            applied.append(f"{origins[dotted]} {shown}" if origins[dotted].startswith("--") else f"{dotted}={shown}")
    if applied:
        where = _Where(source, dict(lines or {}), origins, "with " + ", ".join(applied))
    for key in raw:
        if key not in ("board", "images", "detector", "calibration", "output"):
            raise where.error(str(key), "unknown key; expected one of board, images, detector, calibration, output")
    board = _parse_board(where, raw.get("board"))
    calibration = _parse_calibration(where, raw.get("calibration"))
    return Config(
        board=board,
        images=_parse_images(where, raw.get("images")),
        detector=_parse_detector(where, raw.get("detector")),
        calibration=calibration,
        output=_parse_output(where, raw.get("output"), calibration),
        source=source,
    )


def _deepcopy(value):
    if isinstance(value, Mapping):
        return {k: _deepcopy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deepcopy(v) for v in value]
    return value


def load_config(
    path: str | Path,
    *,
    overrides: Mapping[str, Any] | None = None,
    override_origins: Mapping[str, str] | None = None,
) -> Config:
    """Read and validate a YAML configuration file.

    Parameters
    ----------
    path : str or Path
        The ``board.yaml`` file.
    overrides, override_origins : mapping, optional
        As for :func:`parse_config`.

    Raises
    ------
    ConfigError
        ``path: cannot read ...`` when the file cannot be read;
        ``path:line:column: invalid YAML: ...`` for broken YAML; otherwise as
        :func:`parse_config`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the config file ({exc})") from None
    try:
        raw = yaml.safe_load(text)
        lines = _node_lines(yaml.compose(text, Loader=yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        raise ConfigError(f"{where}: invalid YAML: {problem}") from None
    return parse_config(raw, overrides=overrides, source=str(path), lines=lines, override_origins=override_origins)
