"""Options shared by the commands, and the one place CLI values become config overrides."""

from __future__ import annotations

from pathlib import Path

import click

from calib.config import BACKENDS, Config, load_config, parse_config, parse_pattern, parse_square_size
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
    help="Folder of photos of the board (jpg, png, tif, bmp, pgm; 8/16-bit; grey or colour).",
)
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
    help="Worker processes for reading and detecting images.",
)
method_option = click.option(
    "--method", type=click.Choice(DETECTOR_METHODS), default=None,
    help="Corner detector (overrides detector.method; default subpixel-edge).",
)
backend_option = click.option(
    "--backend", type=click.Choice(BACKENDS), default=None,
    help="Calibration backend (overrides calibration.backend; default opencv).",
)


def echo_report(ctx: click.Context, result) -> None:
    """Print a built report's verdict, notes and files (and, with -v, its times)."""
    click.echo(result.verdict)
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
) -> Config:
    """Load the config file (if any) with the command-line values on top.

    `extra_formats` and `drop_formats` add and remove output formats;
    `formats_option` names the option(s) that asked for that, for messages.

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
    if tuple(formats) != configured:
        overrides["output.formats"] = formats
        origins["output.formats"] = formats_option or "command line"
        if config_path is None:
            config = parse_config(raw, overrides=overrides, override_origins=origins)
        else:
            config = load_config(config_path, overrides=overrides, override_origins=origins)
    return config
