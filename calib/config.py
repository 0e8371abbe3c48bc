"""Run configuration: schema, defaults and validation of ``board.yaml`` files.

A configuration is a YAML mapping with five sections, all optional except
``board``::

    board:        # what the camera looked at
      type: chessboard       # chessboard | charuco
      pattern: [9, 6]        # chessboard: inner corners per row, per column (OpenCV patternSize)
      square_size: 30 mm     # side of one square, with its unit (mm, cm, m, in)
      # charuco only, instead of pattern (see cv2.aruco.CharucoBoard):
      # squares: [8, 8]            # squares in x and y
      # marker_size: 0.75 in       # side of one marker, with its unit
      # dictionary: DICT_4X4_1000  # OpenCV's predefined dictionary name
      # legacy_pattern: false      # the pre-4.6 layout (even number of rows: calib.io, older prints)
      # first_marker_id: 0         # id of the board's first marker
    images:       # how the photos are read
      size_mismatch: error   # error | skip: images whose size differs from the majority
      recursive: false       # also the images in subfolders (names in run.json relative to the folder)
      glob: null             # only the files matching this pattern, relative to the folder, e.g. "*.png"
    detector:     # how corners are found
      method: subpixel-edge  # subpixel-edge | paper | opencv | sb | harris
      coarse: classic        # classic | sb: the OpenCV board finder
      half_window: null      # px; null = chosen per corner from the grid spacing
      flags: null            # list of CALIB_CB_* names for the board finder
    calibration:  # how the camera is solved
      backend: opencv        # opencv | mrcal
      model: pinhole         # pinhole | fisheye | LENSMODEL_OPENCV8 | LENSMODEL_SPLINED_...
      coefficients: null     # pinhole: 4, 5, 8, 12 or 14 (null: see default_coefficients)
      fix: []                # OpenCV fix flags, e.g. [zero_tangent, k3]
      min_views: 3
      focal_estimate: null   # px; seed for mrcal (default from OpenCV's initCameraMatrix2D)
      board_warp: true       # mrcal: solve for the board's flatness deviation
      regularization: true   # mrcal: light regularisation of the distortion
      board_geometry: nominal  # nominal | columns_rows (OpenCV: each column's x, each row's y fitted)
      outliers: {enabled: true, corner_threshold: 4.0, view_threshold: 3.0,
                 min_corner_fraction: 0.5, max_iterations: 10}
    output:
      formats: auto          # or a list of opencv-yaml, ros-yaml, cameramodel, corners-vnl, json, report
      camera_name: camera    # ROS camera_info's camera_name
    cameras:      # a rig: one entry per camera (or one --images per camera)
      - {name: left, images: photos/left}    # name defaults to the folder's name
      - {name: right, images: photos/right}

The defaults live in the dataclasses below and nowhere else; the two that
depend on other keys are decided in one place each: the number of distortion
coefficients by :func:`default_coefficients`, the ``auto`` output formats by
the table :data:`FORMAT_SUPPORT` (which also says which explicit formats a
model can be written in).  ``Config.to_dict()`` is the YAML form again, so
``parse_config(config.to_dict()) == config``.

Unknown keys are errors.  Every error is a :class:`calib.errors.ConfigError`
whose message starts with ``file:line:`` (when the value came from a file)
and names the key path, the bad value and what was expected.

This module imports neither OpenCV nor the detectors (``calib --help`` stays
fast); the detector names come from :mod:`calib.methods`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping, overload

from calib.errors import ConfigError
from calib.methods import CB_FLAGS, COARSE_FINDERS, DETECTOR_METHODS

__all__ = [
    "ARUCO_DICTIONARIES",
    "BACKENDS",
    "BOARD_TYPES",
    "BoardConfig",
    "CalibrationConfig",
    "CAMERA_NAME_RE",
    "CameraConfig",
    "Config",
    "DetectorConfig",
    "FORMAT_SUPPORT",
    "FormatRule",
    "ImagesConfig",
    "OUTPUT_FORMATS",
    "OutlierConfig",
    "OutputConfig",
    "PINHOLE_COEFFICIENTS",
    "auto_formats",
    "default_coefficients",
    "format_square_size",
    "load_config",
    "parse_config",
    "parse_pattern",
    "parse_square_size",
]

BACKENDS = ("opencv", "mrcal")
PINHOLE_COEFFICIENTS = (4, 5, 8, 12, 14)
MRCAL_OPENCV_COEFFICIENTS = (4, 5, 8, 12)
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

BOARD_GEOMETRIES = ("nominal", "columns_rows")
"""Values of ``calibration.board_geometry``: the board's nominal grid, or each column's x and each row's y fitted."""

_SPLINED_RE = re.compile(r"^LENSMODEL_SPLINED_STEREOGRAPHIC_order=(\d+)_Nx=(\d+)_Ny=(\d+)_fov_x_deg=(\d+)$")
_OPENCVN_RE = re.compile(r"^LENSMODEL_OPENCV(\d+)$")
_SQUARE_RE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-z]+)\s*$")


def default_coefficients(backend: str, model: str) -> int:
    """Number of distortion coefficients when ``calibration.coefficients`` is not given.

    The one place this default is decided (:class:`CalibrationConfig` and
    :func:`parse_config` both ask here):

    =============================  =====  ==========================================
    model                          n      why
    =============================  =====  ==========================================
    ``pinhole``, opencv backend    5      OpenCV's default model (k1 k2 p1 p2 k3)
    ``pinhole``, mrcal backend     8      ``LENSMODEL_OPENCV8``, mrcal's usual one
    ``LENSMODEL_OPENCVn`` (mrcal)  n      the name says it
    ``fisheye``                    4      OpenCV's fisheye model (k1..k4)
    ``LENSMODEL_SPLINED_...``      0      the spline has no OpenCV coefficients
    =============================  =====  ==========================================

    Examples
    --------
    >>> default_coefficients("opencv", "pinhole"), default_coefficients("mrcal", "pinhole")
    (5, 8)
    >>> default_coefficients("mrcal", "LENSMODEL_OPENCV12")
    12
    """
    m = _OPENCVN_RE.match(model)
    if m:
        return int(m.group(1))
    if model == "fisheye":
        return 4
    if model.startswith("LENSMODEL_SPLINED"):
        return 0
    return 8 if backend == "mrcal" else 5


@dataclass(frozen=True)
class BoardConfig:
    """The calibration board: a chessboard or a ChArUco board.

    Attributes
    ----------
    pattern : (int, int)
        Inner corners per row and per column, as OpenCV's ``patternSize``;
        for ChArUco its chessboard corners, ``(squares_x - 1, squares_y - 1)``
        (the file gives ``squares`` instead).
    square_size : float
        Side of one square, in `unit`.
    unit : str
        Unit of `square_size` (and of the translations written out).
    type : {"chessboard", "charuco"}
        The board's kind.
    marker_size : float or None
        ChArUco: side of one marker, in `unit`.
    dictionary : str or None
        ChArUco: one of :data:`ARUCO_DICTIONARIES`.
    legacy_pattern : bool
        ChArUco: the pre-4.6 marker layout.
    first_marker_id : int
        ChArUco: id of the board's first marker.
    """

    pattern: tuple[int, int]
    square_size: float
    unit: str = "mm"
    type: str = "chessboard"
    marker_size: float | None = None
    dictionary: str | None = None
    legacy_pattern: bool = False
    first_marker_id: int = 0

    @property
    def squares(self) -> tuple[int, int]:
        """(squares_x, squares_y), ``pattern + 1``."""
        return self.pattern[0] + 1, self.pattern[1] + 1


@dataclass(frozen=True)
class ImagesConfig:
    """How the image folder is read.

    Attributes
    ----------
    size_mismatch : {"error", "skip"}
        What to do with images whose size differs from the most common one:
        stop with an error naming them, or leave them out (recorded per image).
    recursive : bool
        Take the images in subfolders too (hidden ones excepted); each image
        is then named by its path relative to the folder (``left/img01.png``).
    glob : str or None
        Take only the files matching this pattern relative to the folder
        (:meth:`pathlib.Path.glob`: ``*.png``, ``run2_*.jpg``, ``**/*.png``);
        None takes every image file.
    """

    size_mismatch: str = "error"
    recursive: bool = False
    glob: str | None = None


@dataclass(frozen=True)
class DetectorConfig:
    """Corner detection (see :func:`calib.detect.detect_corners`).

    Attributes
    ----------
    method : str
        One of :data:`calib.methods.DETECTOR_METHODS`.
    coarse : {"classic", "sb"}
        The OpenCV board finder that gives the grid order.
    half_window : int or None
        Half side of the refinement window, in pixels; None = per corner.
    flags : tuple of str or None
        Board-finder flag names (keys of :data:`calib.methods.CB_FLAGS`, e.g.
        ``("adaptive_thresh", "fast_check")``); None = OpenCV's defaults.
        :func:`calib.detect.cb_flags` turns them into ``cv2.CALIB_CB_*`` flags.
    """

    method: str = "subpixel-edge"
    coarse: str = "classic"
    half_window: int | None = None
    flags: tuple[str, ...] | None = None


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
        ``LENSMODEL_SPLINED_...`` name.  mrcal's ``LENSMODEL_OPENCVn`` is
        stored as ``"pinhole"`` with n coefficients; with the mrcal backend
        ``"pinhole"`` with n coefficients is solved as ``LENSMODEL_OPENCVn``.
    coefficients : int
        Number of OpenCV distortion coefficients (4 for fisheye; 0 for
        splined).  None when constructing means the model's default, from
        :func:`default_coefficients`; after construction it is always an int.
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
    board_geometry : {"nominal", "columns_rows"}
        ``"columns_rows"``: every column of board points has its own x and
        every row its own y, fitted with the camera
        (:mod:`calib.calibrate.board_geometry`; OpenCV backend only).
    outliers : OutlierConfig

    Examples
    --------
    >>> CalibrationConfig().coefficients, CalibrationConfig(backend="mrcal").coefficients
    (5, 8)
    >>> c = CalibrationConfig(backend="mrcal", model="LENSMODEL_OPENCV12")
    >>> c.model, c.coefficients, c.lensmodel
    ('pinhole', 12, 'LENSMODEL_OPENCV12')
    """

    backend: str = "opencv"
    model: str = "pinhole"
    coefficients: int | None = None
    fix: tuple[str, ...] = ()
    min_views: int = 3
    focal_estimate: float | None = None
    board_warp: bool = True
    regularization: bool = True
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    board_geometry: str = "nominal"

    def __post_init__(self) -> None:
        if self.board_geometry not in BOARD_GEOMETRIES:
            raise ValueError(f"board_geometry must be one of {', '.join(BOARD_GEOMETRIES)}; got {self.board_geometry!r}")
        if self.board_geometry != "nominal" and self.backend != "opencv":
            raise ValueError(f"board_geometry {self.board_geometry} works with the opencv backend only; got {self.backend!r}")
        m = _OPENCVN_RE.match(self.model) if isinstance(self.model, str) else None
        if m:
            implied = int(m.group(1))
            if self.coefficients not in (None, implied):
                raise ValueError(f"model {self.model} has {implied} coefficients; got coefficients={self.coefficients!r}")
            object.__setattr__(self, "model", "pinhole")
            object.__setattr__(self, "coefficients", implied)
        elif self.coefficients is None:
            object.__setattr__(self, "coefficients", default_coefficients(self.backend, self.model))

    @property
    def n_coefficients(self) -> int:
        """`coefficients`, resolved (never None once constructed)."""
        return default_coefficients(self.backend, self.model) if self.coefficients is None else self.coefficients

    @property
    def lensmodel(self) -> str:
        """The mrcal lens model name (``LENSMODEL_OPENCVn`` for pinhole)."""
        if self.model == "pinhole":
            return f"LENSMODEL_OPENCV{self.coefficients}"
        return self.model

    @property
    def is_splined(self) -> bool:
        return self.model.startswith("LENSMODEL_SPLINED")

    @property
    def model_kind(self) -> str:
        """``"pinholeN"`` (N coefficients), ``"fisheye"`` or ``"splined"``, as :data:`FORMAT_SUPPORT` names them."""
        if self.is_splined:
            return "splined"
        if self.model == "pinhole":
            return f"pinhole{self.coefficients}"
        return self.model


@dataclass(frozen=True)
class FormatRule:
    """What one output format holds (a row of :data:`FORMAT_SUPPORT`).

    Attributes
    ----------
    auto : tuple of str
        The backends whose runs write this format when ``output.formats`` is
        ``auto`` (unless the model is one it cannot hold).
    cannot_hold : mapping of str to str
        Model kinds (:attr:`CalibrationConfig.model_kind`) this format cannot
        be written for, each with the reason given to the user.
    """

    auto: tuple[str, ...]
    cannot_hold: Mapping[str, str] = field(default_factory=dict)


_SPLINED_AS_YAML = "a splined model cannot be written as OpenCV or ROS YAML; use cameramodel"

FORMAT_SUPPORT: dict[str, FormatRule] = {
    "opencv-yaml": FormatRule(auto=BACKENDS, cannot_hold={"splined": _SPLINED_AS_YAML}),
    "ros-yaml": FormatRule(auto=(), cannot_hold={
        "splined": _SPLINED_AS_YAML,
        "pinhole12": "ROS camera_info has no 12-coefficient model (plumb_bob has 5, rational_polynomial 8)",
        "pinhole14": "ROS camera_info has no 14-coefficient model (plumb_bob has 5, rational_polynomial 8)",
    }),
    "cameramodel": FormatRule(auto=("mrcal",), cannot_hold={
        "fisheye": "mrcal's .cameramodel has no OpenCV fisheye model",
        "pinhole14": "mrcal's .cameramodel has no 14-coefficient OpenCV model",
    }),
    "corners-vnl": FormatRule(auto=BACKENDS),
    "json": FormatRule(auto=BACKENDS),
    "report": FormatRule(auto=BACKENDS),
}
"""Which backend and model writes which output format: the one table behind
``output.formats: auto`` and the check of an explicit list.

============  ==================  =========================================
format        ``auto`` writes it  cannot hold
============  ==================  =========================================
opencv-yaml   opencv, mrcal       splined
ros-yaml      never (``--ros``)   splined, pinhole 12 and 14
cameramodel   mrcal               fisheye, pinhole 14
corners-vnl   opencv, mrcal
json          opencv, mrcal
report        opencv, mrcal
============  ==================  =========================================
"""

OUTPUT_FORMATS = tuple(FORMAT_SUPPORT)


def auto_formats(calibration: CalibrationConfig) -> tuple[str, ...]:
    """The formats ``output.formats: auto`` means for `calibration` (from :data:`FORMAT_SUPPORT`).

    Examples
    --------
    >>> auto_formats(CalibrationConfig())
    ('opencv-yaml', 'corners-vnl', 'json', 'report')
    >>> auto_formats(CalibrationConfig(backend="mrcal"))
    ('opencv-yaml', 'cameramodel', 'corners-vnl', 'json', 'report')
    """
    kind = calibration.model_kind
    return tuple(name for name, rule in FORMAT_SUPPORT.items()
                 if calibration.backend in rule.auto and kind not in rule.cannot_hold)


@dataclass(frozen=True)
class OutputConfig:
    """What is written to the output folder.

    Attributes
    ----------
    formats : tuple of str
        Subset of :data:`OUTPUT_FORMATS`.  None (``auto``) when constructing
        means :func:`auto_formats` of the calibration; a :class:`Config`
        resolves it, so ``config.output.formats`` is always a tuple.
    camera_name : str
        ``camera_name`` of the ROS camera_info file.
    """

    formats: tuple[str, ...] | None = None
    camera_name: str = "camera"


CAMERA_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")
"""A camera name: a letter or _ first, then letters, digits, _ and - (a FileStorage key and a folder name)."""


@dataclass(frozen=True)
class CameraConfig:
    """One camera of a rig.

    Attributes
    ----------
    name : str
        The camera's name (:data:`CAMERA_NAME_RE`): its output folder
        ``out/<name>/`` and its name in ``rig.yaml`` and ``stereo.yaml``.
    images : str
        Its folder of images (relative to the current directory).
    """

    name: str
    images: str


@dataclass(frozen=True)
class Config:
    """A validated run configuration (see the module docstring for the schema).

    `source` (the file it was read from, for messages) is not part of the
    value: two configs that say the same are equal wherever they came from.

    Examples
    --------
    >>> cfg = Config(board=BoardConfig((9, 6), 30.0), calibration=CalibrationConfig(backend="mrcal"))
    >>> cfg.output.formats
    ('opencv-yaml', 'cameramodel', 'corners-vnl', 'json', 'report')
    >>> cfg == parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"},
    ...                      "calibration": {"backend": "mrcal"}})
    True
    """

    board: BoardConfig
    images: ImagesConfig = field(default_factory=ImagesConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    cameras: tuple[CameraConfig, ...] = ()
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.output.formats is None:
            object.__setattr__(self, "output",
                               dataclasses.replace(self.output, formats=auto_formats(self.calibration)))

    @property
    def formats(self) -> tuple[str, ...]:
        """The output formats, ``output.formats`` with ``auto`` resolved."""
        return self.output.formats or ()

    def to_dict(self) -> dict[str, Any]:
        """The configuration in the ``board.yaml`` form, every default written out.

        Plain data (lists, not tuples) that :func:`parse_config` reads back to
        an equal config, and that ``yaml.safe_dump`` writes as a valid config
        file; run.json stores it.  `source` is not included.

        Examples
        --------
        >>> cfg = parse_config({"board": {"pattern": "9x6", "square_size": "2.5cm"}})
        >>> cfg.to_dict()["board"]
        {'pattern': [9, 6], 'square_size': '2.5 cm'}
        >>> parse_config(cfg.to_dict()) == cfg
        True
        """
        d = _plain(dataclasses.asdict(self))
        del d["source"]
        if not self.cameras:
            del d["cameras"]  # a single camera's config reads as it always did
        b = self.board
        if b.type == "charuco":
            d["board"] = {"type": "charuco", "squares": list(b.squares),
                          "square_size": format_square_size(b.square_size, b.unit),
                          "marker_size": format_square_size(b.marker_size or 0.0, b.unit),
                          "dictionary": b.dictionary, "legacy_pattern": b.legacy_pattern,
                          "first_marker_id": b.first_marker_id}
        else:
            d["board"] = {"pattern": list(b.pattern), "square_size": format_square_size(b.square_size, b.unit)}
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str | None = None) -> Config:
        """Read back a :meth:`to_dict` form (run.json's ``config``), validated by :func:`parse_config`.

        Also reads the form calib 0.1.0 wrote to run.json (``dataclasses.asdict``:
        ``board.square_size`` a number with a separate ``board.unit``,
        ``detector.flags`` a ``cv2.CALIB_CB_*`` int, a top-level ``source``).

        Parameters
        ----------
        d : mapping
            The stored config.
        source : str, optional
            Where it was read from, for messages (e.g. the run.json path).

        Raises
        ------
        ConfigError
            As :func:`parse_config`.
        """
        return parse_config(_from_calib_0_1(d), source=source)


def format_square_size(size: float, unit: str) -> str:
    """The ``board.square_size`` text of a length: the inverse of :func:`parse_square_size`.

    The number is written with as many digits as it takes to read back the
    same float.

    Examples
    --------
    >>> format_square_size(30.0, "mm"), format_square_size(0.1, "m"), format_square_size(1e-5, "m")
    ('30 mm', '0.1 m', '1e-05 m')
    """
    text = repr(float(size))
    return f"{text.removesuffix('.0')} {unit}"


def _plain(value):
    """Tuples to lists, all the way down (what YAML's safe dumper and JSON write)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _from_calib_0_1(d):
    """calib 0.1.0's run.json config (``dataclasses.asdict``) in today's form; anything else as it is."""
    if not isinstance(d, Mapping):
        return d
    board = d.get("board")
    if "source" not in d and not (isinstance(board, Mapping) and "unit" in board):
        return d
    d = {k: _deepcopy(v) for k, v in d.items() if k != "source"}
    if isinstance(board, Mapping) and "unit" in board:
        board = d["board"]
        unit, size = board.pop("unit"), board.get("square_size")
        if isinstance(size, (int, float)) and not isinstance(size, bool) and isinstance(unit, str):
            board["square_size"] = format_square_size(size, unit)
    detector = d.get("detector")
    if isinstance(detector, dict):
        flags = detector.get("flags")
        known = sum(CB_FLAGS.values())
        if isinstance(flags, int) and not isinstance(flags, bool) and flags & ~known == 0:
            detector["flags"] = [name for name, bit in CB_FLAGS.items() if flags & bit]
    return d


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
    import yaml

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


@overload
def _int(where: _Where, path: str, value, *, minimum: int, allow_none: Literal[False] = ...) -> int: ...
@overload
def _int(where: _Where, path: str, value, *, minimum: int, allow_none: Literal[True]) -> int | None: ...
def _int(where: _Where, path: str, value, *, minimum: int, allow_none: bool = False) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise where.error(path, f"expected an integer >= {minimum}{' or null' if allow_none else ''}; got {value!r}")
    return value


@overload
def _float(where: _Where, path: str, value, *, minimum: float, allow_none: Literal[False] = ...,
           strict: bool = True) -> float: ...
@overload
def _float(where: _Where, path: str, value, *, minimum: float, allow_none: Literal[True],
           strict: bool = True) -> float | None: ...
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


def _cb_flags(where: _Where, path: str, value) -> tuple[str, ...] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise where.error(path, f"expected a list of board-finder flag names ({', '.join(CB_FLAGS)}); got {value!r}")
    for name in value:
        if name not in CB_FLAGS:
            raise where.error(path, f"unknown flag {name!r}; expected some of {', '.join(CB_FLAGS)}")
    return tuple(dict.fromkeys(value))


def _keys(cls) -> tuple[str, ...]:
    """A section's keys: its dataclass's fields."""
    return tuple(f.name for f in dataclasses.fields(cls))


# --------------------------------------------------------------------------- sections
#
# Each parser reads a missing key as its dataclass's default (``d = Section()``);
# no default is written twice.


BOARD_TYPES = ("chessboard", "charuco")
"""The values of ``board.type``."""

ARUCO_DICTIONARIES = {
    **{f"DICT_{n}X{n}_{k}": k for n in (4, 5, 6, 7) for k in (50, 100, 250, 1000)},
    "DICT_ARUCO_ORIGINAL": 1024,
    "DICT_APRILTAG_16h5": 30,
    "DICT_APRILTAG_25h9": 35,
    "DICT_APRILTAG_36h10": 2320,
    "DICT_APRILTAG_36h11": 587,
    "DICT_ARUCO_MIP_36h12": 250,
}
"""OpenCV's predefined ArUco dictionaries (``cv2.aruco.DICT_*`` names) and their number of markers."""

_CHARUCO_KEYS = ("type", "squares", "square_size", "marker_size", "dictionary", "legacy_pattern", "first_marker_id")


def _parse_board(where: _Where, raw) -> BoardConfig:
    if raw is None:
        raise where.error("board", "missing; expected a mapping with pattern and square_size")
    if isinstance(raw, dict) and "type" in raw:
        kind = _choice(where, "board.type", raw["type"], BOARD_TYPES)
        if kind == "charuco":
            return _parse_charuco(where, _section(where, "board", raw, _CHARUCO_KEYS))
    raw = _section(where, "board", raw, ("type", "pattern", "square_size"))
    if "pattern" not in raw:
        raise where.error("board.pattern", "missing; expected [cols, rows], the inner corners per row and per column")
    pattern = parse_pattern(raw["pattern"], where=where)
    if "square_size" not in raw:
        raise where.error("board.square_size", "missing; expected a length with its unit, like '30 mm'")
    size, unit = parse_square_size(raw["square_size"], where=where)
    return BoardConfig(pattern=pattern, square_size=size, unit=unit)


def _parse_charuco(where: _Where, raw: dict) -> BoardConfig:
    """The ``board:`` section of a ChArUco board (``type: charuco``)."""
    d = BoardConfig((2, 2), 1.0)
    if "squares" not in raw:
        raise where.error("board.squares", "missing; expected [squares_x, squares_y], the squares per row and column")
    squares = parse_pattern(raw["squares"], where=where, path="board.squares")
    if "square_size" not in raw:
        raise where.error("board.square_size", "missing; expected a length with its unit, like '25.4 mm'")
    size, unit = parse_square_size(raw["square_size"], where=where)
    if "marker_size" not in raw:
        raise where.error("board.marker_size", "missing; expected a length with its unit, like '19.05 mm'")
    msize, munit = parse_square_size(raw["marker_size"], where=where, path="board.marker_size")
    marker = float(f"{msize * UNITS_TO_MM[munit] / UNITS_TO_MM[unit]:.12g}")
    if not marker < size:
        raise where.error("board.marker_size", f"must be smaller than board.square_size "
                                               f"({format_square_size(size, unit)}); got {raw['marker_size']!r}")
    if "dictionary" not in raw:
        raise where.error("board.dictionary", "missing; expected an OpenCV dictionary name, like DICT_4X4_1000")
    dictionary = _choice(where, "board.dictionary", raw["dictionary"], tuple(ARUCO_DICTIONARIES))
    legacy = _bool(where, "board.legacy_pattern", raw.get("legacy_pattern", d.legacy_pattern))
    first = _int(where, "board.first_marker_id", raw.get("first_marker_id", d.first_marker_id), minimum=0)
    n_markers = (squares[0] * squares[1]) // 2
    if first + n_markers > ARUCO_DICTIONARIES[dictionary]:
        raise where.error("board.dictionary", f"{dictionary} has {ARUCO_DICTIONARIES[dictionary]} markers; the board "
                                              f"needs ids {first}..{first + n_markers - 1}")
    return BoardConfig(pattern=(squares[0] - 1, squares[1] - 1), square_size=size, unit=unit, type="charuco",
                       marker_size=marker, dictionary=dictionary, legacy_pattern=legacy, first_marker_id=first)


def _parse_images(where: _Where, raw) -> ImagesConfig:
    raw = _section(where, "images", raw, _keys(ImagesConfig))
    d = ImagesConfig()
    pattern = raw.get("glob", d.glob)
    if pattern is not None and (not isinstance(pattern, str) or not pattern.strip() or pattern.startswith("/")
                                or ".." in Path(pattern).parts):
        raise where.error("images.glob", f"expected a file pattern relative to the image folder, like '*.png'; "
                                         f"got {pattern!r}")
    return ImagesConfig(
        size_mismatch=_choice(where, "images.size_mismatch", raw.get("size_mismatch", d.size_mismatch), SIZE_MISMATCH),
        recursive=_bool(where, "images.recursive", raw.get("recursive", d.recursive)),
        glob=pattern,
    )


def _parse_detector(where: _Where, raw) -> DetectorConfig:
    p = "detector"
    raw = _section(where, p, raw, _keys(DetectorConfig))
    d = DetectorConfig()
    return DetectorConfig(
        method=_choice(where, f"{p}.method", raw.get("method", d.method), DETECTOR_METHODS),
        coarse=_choice(where, f"{p}.coarse", raw.get("coarse", d.coarse), COARSE_FINDERS),
        half_window=_int(where, f"{p}.half_window", raw.get("half_window", d.half_window), minimum=2,
                         allow_none=True),
        flags=_cb_flags(where, f"{p}.flags", raw.get("flags", d.flags)),
    )


def _parse_outliers(where: _Where, raw) -> OutlierConfig:
    p = "calibration.outliers"
    raw = _section(where, p, raw, _keys(OutlierConfig))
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
    raw = _section(where, p, raw, _keys(CalibrationConfig))
    d = CalibrationConfig()
    backend = _choice(where, f"{p}.backend", raw.get("backend", d.backend), BACKENDS)
    model = raw.get("model", d.model)
    coefficients = raw.get("coefficients")  # None: default_coefficients(backend, model)
    fix = raw.get("fix", d.fix)
    if fix is None:
        fix = ()
    if not isinstance(fix, (list, tuple)) or not all(isinstance(v, str) for v in fix):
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
        if _OPENCVN_RE.match(model):
            implied = default_coefficients(backend, model)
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
        if fix:
            raise where.error(f"{p}.fix", f"only the opencv backend can fix parameters; got {list(fix)!r}")
    board_geometry = _choice(where, f"{p}.board_geometry", raw.get("board_geometry", d.board_geometry),
                             BOARD_GEOMETRIES)
    if board_geometry != "nominal" and backend != "opencv":
        raise where.error(f"{p}.board_geometry", f"{board_geometry} works with the opencv backend only "
                                                 "(mrcal fits its own board_warp); got backend mrcal")

    if coefficients is None:
        coefficients = default_coefficients(backend, model)
    if model == "pinhole":
        allowed = PINHOLE_COEFFICIENTS if backend == "opencv" else MRCAL_OPENCV_COEFFICIENTS
        if isinstance(coefficients, bool) or coefficients not in allowed:
            raise where.error(
                f"{p}.coefficients",
                f"expected one of {', '.join(map(str, allowed))} for the {backend} pinhole model; got {coefficients!r}",
            )
        fix_names: tuple[str, ...] = PINHOLE_FIX
    elif model == "fisheye":
        if coefficients != 4:
            raise where.error(f"{p}.coefficients", f"the fisheye model has 4 coefficients; got {coefficients!r}")
        fix_names = FISHEYE_FIX
    else:
        fix_names = ()
    for name in fix:
        if name not in fix_names:
            raise where.error(f"{p}.fix", f"unknown parameter {name!r} for the {model} model; expected some of "
                                          f"{', '.join(fix_names)}")

    return CalibrationConfig(
        backend=backend,
        model=model,
        coefficients=int(coefficients),
        fix=tuple(fix),
        min_views=_int(where, f"{p}.min_views", raw.get("min_views", d.min_views), minimum=2),
        focal_estimate=_float(where, f"{p}.focal_estimate", raw.get("focal_estimate", d.focal_estimate),
                              minimum=0.0, allow_none=True),
        board_warp=_bool(where, f"{p}.board_warp", raw.get("board_warp", d.board_warp)),
        regularization=_bool(where, f"{p}.regularization", raw.get("regularization", d.regularization)),
        outliers=_parse_outliers(where, raw.get("outliers")),
        board_geometry=board_geometry,
    )


def _parse_cameras(where: _Where, raw) -> tuple[CameraConfig, ...]:
    if raw is None:
        return ()
    expected = "a list of {name: ..., images: folder} entries, one per camera"
    if not isinstance(raw, (list, tuple)):
        raise where.error("cameras", f"expected {expected}; got {raw!r}")
    cameras: list[CameraConfig] = []
    for i, entry in enumerate(raw):
        path = f"cameras.{i}"
        if isinstance(entry, str):
            entry = {"images": entry}
        entry = _section(where, path, entry, _keys(CameraConfig))
        images = entry.get("images")
        if not isinstance(images, str) or not images.strip():
            raise where.error(f"{path}.images", f"expected the camera's image folder; got {images!r}")
        name = entry.get("name", Path(images.rstrip("/")).name)
        if not isinstance(name, str) or not CAMERA_NAME_RE.fullmatch(name):
            raise where.error(f"{path}.name", f"expected a name of letters, digits, _ and -, starting with a "
                                              f"letter or _; got {name!r}")
        if name in [c.name for c in cameras]:
            raise where.error(f"{path}.name", f"camera names must differ; {name!r} is used twice "
                                              "(give each camera a name)")
        cameras.append(CameraConfig(name=name, images=images))
    return tuple(cameras)


def _parse_output(where: _Where, raw, calibration: CalibrationConfig) -> OutputConfig:
    p = "output"
    raw = _section(where, p, raw, _keys(OutputConfig))
    d = OutputConfig()
    formats = raw.get("formats", "auto")
    if formats == "auto":
        formats = d.formats  # None: the Config resolves it with auto_formats(calibration)
    elif not isinstance(formats, (list, tuple)) or not all(isinstance(v, str) and v in OUTPUT_FORMATS
                                                           for v in formats):
        raise where.error(f"{p}.formats", f"expected auto or a list of {', '.join(OUTPUT_FORMATS)}; got {formats!r}")
    else:
        kind = calibration.model_kind
        for name, rule in FORMAT_SUPPORT.items():
            if name in formats and kind in rule.cannot_hold:
                raise where.error(f"{p}.formats", rule.cannot_hold[kind])
        formats = tuple(dict.fromkeys(formats))
    name = raw.get("camera_name", d.camera_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_./-]+", name):
        raise where.error(f"{p}.camera_name", f"expected a name of letters, digits and _ . / -; got {name!r}")
    return OutputConfig(formats=formats, camera_name=name)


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
    raw = dict(_deepcopy(raw))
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
        if key not in ("board", "images", "detector", "calibration", "output", "cameras"):
            raise where.error(str(key), "unknown key; expected one of board, images, detector, calibration, "
                                        "output, cameras")
    board = _parse_board(where, raw.get("board"))
    calibration = _parse_calibration(where, raw.get("calibration"))
    return Config(
        board=board,
        images=_parse_images(where, raw.get("images")),
        detector=_parse_detector(where, raw.get("detector")),
        calibration=calibration,
        output=_parse_output(where, raw.get("output"), calibration),
        cameras=_parse_cameras(where, raw.get("cameras")),
        source=source,
    )


def _deepcopy(value: Any) -> Any:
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
    import yaml  # here, not at the top: ``calib --help`` need not load it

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
