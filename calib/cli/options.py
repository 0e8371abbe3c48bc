"""Options shared by the commands, and the one place CLI values become config overrides."""

from __future__ import annotations

from pathlib import Path

import click

from calib.config import BACKENDS, BOARD_GEOMETRIES, Config, load_config, parse_config, parse_pattern, parse_square_size
from calib.errors import ConfigError
from calib.methods import DETECTOR_METHODS
from calib.parallel import default_jobs


def _pattern(ctx, param, value):
    if value is None:
        return None
    try:
        return parse_pattern(value, path=param.opts[0])
    except ConfigError as exc:
        raise click.BadParameter(str(exc).split(": ", 1)[-1]) from None


def _square(ctx, param, value):
    if value is None:
        return None
    try:
        size, unit = parse_square_size(value, path=param.opts[0])
    except ConfigError as exc:
        raise click.BadParameter(str(exc).split(": ", 1)[-1]) from None
    return f"{size:g} {unit}"


images_option = click.option(
    "--images", "images", required=True, metavar="DIR", type=click.Path(file_okay=True, path_type=Path),
    help="Folder of photos of the board (jpg, png, tif, bmp, pgm; 8/16-bit; grey or colour), or a glob "
         "in quotes ('photos/*.png', 'photos/**/*.jpg').",
)
recursive_option = click.option(
    "--recursive", "-r", "recursive", is_flag=True,
    help="Also take the images in subfolders (images.recursive); run.json names them by their path below DIR.",
)


def image_source(images: Path, recursive: bool = False) -> tuple[Path, dict[str, tuple]]:
    """The folder of an --images value and its config overrides (images.glob, images.recursive).

    ``--images 'photos/run2_*.png'`` is the folder ``photos`` with
    ``images.glob: run2_*.png``; a folder or file that exists as given is
    never read as a glob.
    """
    from calib.io.images import split_glob

    folder, pattern = split_glob(str(images))
    more: dict[str, tuple] = {}
    if pattern is not None:
        more["images.glob"] = (pattern, "--images")
    if recursive:
        more["images.recursive"] = (True, "--recursive")
    return folder, more
config_option = click.option(
    "--config", "config_path", metavar="FILE", type=click.Path(path_type=Path),
    help="Board and calibration settings (YAML, see configs/). Options below override it.",
)
pattern_option = click.option(
    "--pattern", callback=_pattern, metavar="COLSxROWS",
    help="Inner corners per row and per column, e.g. 9x6 (overrides board.pattern).",
)
square_option = click.option(
    "--square-size", "square_size", callback=_square, metavar="LENGTH",
    help="Side of one square with its unit, e.g. '30mm' (overrides board.square_size).",
)
out_option = click.option(
    "--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False, path_type=Path), default=None,
    help="Output folder (created if needed).  [default: calib-out]",
)
jobs_option = click.option(
    "--jobs", "-j", metavar="N", type=click.IntRange(min=1), default=default_jobs, show_default="all CPUs",
    help="Worker processes for detecting the images, and for the report's hold-out calibrations.",
)
report_jobs_option = click.option(
    "--jobs", "-j", metavar="N", type=click.IntRange(min=1), default=default_jobs, show_default="all CPUs",
    help="Worker processes for the report's hold-out calibrations (nothing is detected again).",
)
method_option = click.option(
    "--method", type=click.Choice(DETECTOR_METHODS), default=None,
    help="Corner detector (overrides detector.method; default subpixel-edge).",
)
backend_option = click.option(
    "--backend", type=click.Choice(BACKENDS), default=None,
    help="Calibration backend (overrides calibration.backend; default opencv).",
)


_MODELS = ("pinhole", "fisheye")


def camera_model_options(f):
    """OpenCV's common calibration settings as options: --model, --coefficients, --fix-*, --camera-name,
    --skip-odd-sizes (each overrides its config key)."""
    for option in reversed((
        click.option("--model", type=click.Choice(_MODELS), default=None,
                     help="Lens model (overrides calibration.model; fisheye has 4 coefficients)."),
        click.option("--coefficients", type=int, default=None, metavar="N",
                     help="Distortion coefficients of the pinhole model: 4, 5, 8, 12 or 14 "
                          "(overrides calibration.coefficients)."),
        click.option("--fix-aspect-ratio", "fix_aspect_ratio", is_flag=True,
                     help="Keep fx/fy fixed (adds aspect_ratio to calibration.fix; OpenCV's CALIB_FIX_ASPECT_RATIO)."),
        click.option("--zero-tangent", "zero_tangent", is_flag=True,
                     help="No tangential distortion, p1 = p2 = 0 (adds zero_tangent to calibration.fix)."),
        click.option("--fix-principal-point", "fix_principal_point", is_flag=True,
                     help="Keep cx, cy at the image centre (adds principal_point to calibration.fix)."),
        click.option("--board-geometry", "board_geometry", type=click.Choice(BOARD_GEOMETRIES), default=None,
                     help="nominal, or columns_rows: fit each board column's x and each row's y with the camera "
                          "(a board on a screen or from a printer; overrides calibration.board_geometry)."),
        click.option("--camera-name", "camera_name", default=None, metavar="NAME",
                     help="camera_name in camera_info.yaml (overrides output.camera_name)."),
        click.option("--skip-odd-sizes", "skip_odd_sizes", is_flag=True,
                     help="Leave out images whose size differs from the majority (images.size_mismatch: skip)."),
    )):
        f = option(f)
    return f


def model_overrides(*, model=None, coefficients=None, fix_aspect_ratio=False, zero_tangent=False,
                    fix_principal_point=False, camera_name=None, skip_odd_sizes=False,
                    board_geometry=None) -> dict[str, tuple]:
    """The config overrides of :func:`camera_model_options`: key -> (value, option); `fix_add` for calibration.fix."""
    out: dict[str, tuple] = {}
    if model is not None:
        out["calibration.model"] = (model, "--model")
    if coefficients is not None:
        out["calibration.coefficients"] = (coefficients, "--coefficients")
    if board_geometry is not None:
        out["calibration.board_geometry"] = (board_geometry, "--board-geometry")
    if camera_name is not None:
        out["output.camera_name"] = (camera_name, "--camera-name")
    if skip_odd_sizes:
        out["images.size_mismatch"] = ("skip", "--skip-odd-sizes")
    fixes = [(name, opt) for name, opt, on in (("aspect_ratio", "--fix-aspect-ratio", fix_aspect_ratio),
                                                ("zero_tangent", "--zero-tangent", zero_tangent),
                                                ("principal_point", "--fix-principal-point", fix_principal_point))
             if on]
    if fixes:
        out["fix_add"] = (tuple(n for n, _ in fixes), " ".join(o for _, o in fixes))
    return out


def echo_report(ctx: click.Context, result) -> None:
    """Print a built report's verdicts (the calibration's, then the detectors'), notes and files."""
    usability = result.report.get("usability")
    if usability:
        click.echo(f"calibration: {usability['text']}")
    click.echo(f"detectors: {result.verdict}")
    for note in result.report["notes"]:
        click.echo(f"note: {note}")
    for key in ("html", "md", "json"):
        click.echo(f"wrote {result.files[key]}")
    if ctx.obj["verbose"]:
        click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings_s.items()))


def build_config(
    config_path: Path | None,
    *,
    pattern=None,
    square_size=None,
    method=None,
    backend=None,
    extra_formats: tuple[str, ...] = (),
    drop_formats: tuple[str, ...] = (),
    formats_option: str = "",
    need_square: bool = True,
    more: dict[str, tuple] | None = None,
) -> Config:
    """Load the config file (if any) with the command-line values on top.

    `extra_formats` and `drop_formats` add and remove output formats;
    `formats_option` names the option(s) that asked for that, for messages.
    `more` holds further overrides, key -> (value, option) (:func:`model_overrides`);
    its ``fix_add`` names are added to the file's ``calibration.fix``.

    Raises
    ------
    click.UsageError
        When neither --config nor --pattern says what the board is.
    ConfigError
        For an invalid file or an override the config rejects.
    """
    overrides = {"board.pattern": None if pattern is None else list(pattern),
                 "board.square_size": square_size, "detector.method": method, "calibration.backend": backend}
    origins = {"board.pattern": "--pattern", "board.square_size": "--square-size",
               "detector.method": "--method", "calibration.backend": "--backend"}
    origins = {k: v for k, v in origins.items() if overrides[k] is not None}
    more = dict(more or {})
    fix_add = more.pop("fix_add", None)
    for key, (value, option) in more.items():
        overrides[key] = value
        origins[key] = option
    if config_path is None:
        if pattern is None:
            raise click.UsageError("give --config FILE, or --pattern COLSxROWS (and --square-size) for the board")
        raw = {"board": {"square_size": "1 mm"}} if (square_size is None and not need_square) else {"board": {}}
        if square_size is None and need_square:
            raise click.UsageError("give --square-size (e.g. 30mm) with --pattern, or use --config FILE")
        config = parse_config(raw, overrides=overrides, override_origins=origins)
    else:
        config = load_config(config_path, overrides=overrides, override_origins=origins)
    configured = config.formats
    formats = [f for f in configured if f not in drop_formats]
    formats += [f for f in extra_formats if f not in formats]
    again = False
    if tuple(formats) != configured:
        overrides["output.formats"] = formats
        origins["output.formats"] = formats_option or "command line"
        again = True
    if fix_add is not None:
        names, option = fix_add
        fix = list(config.calibration.fix) + [n for n in names if n not in config.calibration.fix]
        if tuple(fix) != config.calibration.fix:
            overrides["calibration.fix"] = fix
            origins["calibration.fix"] = option
            again = True
    if again:
        if config_path is None:
            config = parse_config(raw, overrides=overrides, override_origins=origins)
        else:
            config = load_config(config_path, overrides=overrides, override_origins=origins)
    return config
