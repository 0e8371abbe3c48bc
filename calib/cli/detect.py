"""``calib detect``: corners only."""

from __future__ import annotations

from pathlib import Path

import click

from calib.cli.options import (
    build_config,
    config_option,
    images_option,
    jobs_option,
    method_option,
    out_option,
    pattern_option,
    recursive_option,
    image_source,
)


@click.command()
@images_option
@config_option
@out_option
@jobs_option
@method_option
@pattern_option
@recursive_option
@click.pass_context
def detect(ctx, images: Path, config_path: Path | None, out_dir: Path | None, jobs: int, method,
           pattern, recursive: bool) -> None:
    """Find and refine the board's corners in every image; no calibration.

    Writes corners.vnl (filename x y weight, '-' for a missing corner; the
    layout mrcal's tools read) and run.json (every image's status, corners
    and uncertainties) to the output folder.

    \b
    Example:
      calib detect --images photos/ --pattern 9x6 --out corners/
    """
    from calib.pipeline import run_detection

    folder, more = image_source(images, recursive)
    config = build_config(config_path, pattern=pattern, method=method, need_square=False, more=more)
    result = run_detection(folder, config, out_dir=out_dir or Path("calib-out"), jobs=jobs,
                           progress=ctx.obj["progress"])
    click.echo(result.summary())
    if ctx.obj["verbose"]:
        click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings_s.items()))
