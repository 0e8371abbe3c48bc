"""``calib compare``: the detector comparison alone, calib's corners against the baselines'."""

from __future__ import annotations

from pathlib import Path

import click

from calib.cli.options import (
    echo_report,
    backend_option,
    build_config,
    config_option,
    images_option,
    jobs_option,
    method_option,
    pattern_option,
    square_option,
)


@click.command()
@images_option
@config_option
@click.option("--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False, path_type=Path),
              default=Path("calib-compare"), show_default=True, help="Where the comparison and the report go.")
@jobs_option
@backend_option
@method_option
@pattern_option
@square_option
@click.pass_context
def compare(ctx, images: Path, config_path: Path | None, out_dir: Path, jobs: int, backend, method, pattern,
            square_size) -> None:
    """Compare calib's corner detector with the baselines on your photos.

    Detects the board in every image of DIR with calib's detector (or
    --method) and with the baselines -- OpenCV findChessboardCorners +
    cornerSubPix, findChessboardCornersSB, and the Harris baseline of the
    paper -- calibrates each the same way (the config's model and backend),
    and writes report.html, report.md and report.json to --out, with each
    method's corners in --out/compare/.  No camera files are written; use
    calib run for those.

    \b
    Example:
      calib compare --images photos/ --config configs/opencv-9x6-30mm.yaml --out compare/
    """
    from calib.report import compare_detectors

    config = build_config(config_path, pattern=pattern, square_size=square_size, method=method, backend=backend)
    result = compare_detectors(images, config, out_dir, jobs=jobs, progress=ctx.obj["progress"])
    echo_report(ctx, result)
