"""``calib run``: detect, calibrate, write the camera files."""

from __future__ import annotations

from pathlib import Path

import click

from calib.cli.options import (
    backend_option,
    build_config,
    camera_model_options,
    model_overrides,
    config_option,
    images_option,
    jobs_option,
    method_option,
    out_option,
    pattern_option,
    square_option,
)


@click.command()
@images_option
@config_option
@out_option
@jobs_option
@backend_option
@method_option
@pattern_option
@square_option
@camera_model_options
@click.option("--ros", "ros", is_flag=True, help="Also write camera_info.yaml (ROS camera_info layout).")
@click.option("--no-report", "no_report", is_flag=True, help="Do not build the report.")
@click.option("--baselines", "baselines", type=click.Choice(("cheap", "all", "none")), default="cheap",
              show_default=True,
              help="Detectors the report compares with: cheap = OpenCV's classic corners only; all = also "
                   "findChessboardCornersSB and Harris (slower); none = no comparison.")
@click.option("--no-baselines", "no_baselines", is_flag=True, help="Same as --baselines none.")
@click.pass_context
def run(ctx, images: Path, config_path: Path | None, out_dir: Path | None, jobs: int, backend, method,
        pattern, square_size, model, coefficients, fix_aspect_ratio, zero_tangent, fix_principal_point,
        camera_name, skip_odd_sizes, ros: bool, no_report: bool, baselines: str, no_baselines: bool) -> None:
    """Calibrate a camera from a folder of board photos.

    Reads every image in DIR, finds and refines the board's corners in
    parallel, calibrates with the chosen backend while rejecting outlier
    corners and views (each with its reason), writes camera.yaml (OpenCV
    FileStorage), corners.vnl and run.json (plus camera_info.yaml with --ros,
    camera.cameramodel with mrcal) to the output folder, and prints a
    summary.  Images that cannot be read or show no board are skipped and
    recorded; the run goes on.

    \b
    Example:
      calib run --images photos/ --config configs/opencv-9x6-30mm.yaml --out out/ --jobs 4
    """
    import time

    from calib.io.run_folder import publish_run, staged_run
    from calib.pipeline import run_calibration

    config = build_config(config_path, pattern=pattern, square_size=square_size, method=method,
                          backend=backend, extra_formats=("ros-yaml",) if ros else (),
                          drop_formats=("report",) if no_report else (),
                          formats_option=" ".join(o for o, on in (("--ros", ros), ("--no-report", no_report)) if on),
                          more=model_overrides(model=model, coefficients=coefficients,
                                               fix_aspect_ratio=fix_aspect_ratio, zero_tangent=zero_tangent,
                                               fix_principal_point=fix_principal_point, camera_name=camera_name,
                                               skip_odd_sizes=skip_odd_sizes))
    out = out_dir or Path("calib-out")
    # the whole run -- camera files, run.json, the report -- is built aside and published at once, so that
    # an error or Ctrl-C leaves --out as it was, and no file of an earlier run stays beside this one's
    with staged_run(out) as stage:
        result = run_calibration(images, config, out_dir=stage, jobs=jobs, progress=ctx.obj["progress"])
        if "report" in config.formats:
            from calib.report import build_report_or_reason

            t0 = time.perf_counter()
            which = "none" if no_baselines else baselines
            result.report_error = build_report_or_reason(stage, baselines=which != "none",
                                                         baseline_set="cheap" if which == "none" else which,
                                                         jobs=jobs, progress=ctx.obj["progress"], folder=out)
            result.timings_s["report"] = time.perf_counter() - t0
            if not result.report_error and (stage / "report.html").is_file():
                result.files["report"] = stage / "report.html"
        publish_run(stage, out)
    result.out_dir = out
    result.files = {fmt: out / path.name for fmt, path in result.files.items()}
    click.echo(result.summary())
    if "report" in result.files:
        _echo_usability(out / "report.json")
    if ctx.obj["verbose"]:
        click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings_s.items()))


def _echo_usability(report_json: Path) -> None:
    """The report's one-line verdict on the calibration, for the terminal."""
    import json

    try:
        usability = json.loads(report_json.read_text(encoding="utf-8")).get("usability")
    except (OSError, ValueError):
        return
    if usability:
        click.echo(f"calibration: {usability['text']}")
