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
    jobs_option,
    method_option,
    out_option,
    pattern_option,
    square_option,
)


@click.command()
@click.option("--images", "images", multiple=True, metavar="DIR", type=click.Path(file_okay=True, path_type=Path),
              help="Folder of photos of the board (jpg, png, tif, bmp, pgm; 8/16-bit; grey or colour). "
                   "Give it once per camera to calibrate a rig (the first is the reference); "
                   "or list the cameras under cameras: in the config.")
@click.option("--pair-by", "pair_by", type=click.Choice(("number", "order")), default="number", show_default=True,
              help="Rig: pair the cameras' frames by the last number in the file name, or by sorted position.")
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
def run(ctx, images: tuple[Path, ...], pair_by: str, config_path: Path | None, out_dir: Path | None, jobs: int,
        backend, method, pattern, square_size, model, coefficients, fix_aspect_ratio, zero_tangent,
        fix_principal_point, camera_name, skip_odd_sizes, ros: bool, no_report: bool, baselines: str,
        no_baselines: bool) -> None:
    """Calibrate a camera, or a rig of cameras, from folders of board photos.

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
    from calib.pipeline import run_calibration, write_run_files

    if not images and (config_path is None or not config_path.is_file()):
        raise click.UsageError(_NO_IMAGES)  # only a config file can list the cameras instead
    config = build_config(config_path, pattern=pattern, square_size=square_size, method=method,
                          backend=backend, extra_formats=("ros-yaml",) if ros else (),
                          drop_formats=("report",) if no_report else (),
                          formats_option=" ".join(o for o, on in (("--ros", ros), ("--no-report", no_report)) if on),
                          more=model_overrides(model=model, coefficients=coefficients,
                                               fix_aspect_ratio=fix_aspect_ratio, zero_tangent=zero_tangent,
                                               fix_principal_point=fix_principal_point, camera_name=camera_name,
                                               skip_odd_sizes=skip_odd_sizes))
    out = out_dir or Path("calib-out")
    which = "none" if no_baselines else baselines
    cameras = camera_folders(images, config)
    if len(cameras) > 1:
        _run_rig(ctx, cameras, config, out_dir=out, jobs=jobs, pair_by=pair_by, baselines=which != "none")
        return
    # the whole run -- camera files, run.json, the report -- is built aside and published at once, so that
    # an error or Ctrl-C leaves --out as it was, and no file of an earlier run stays beside this one's
    result = run_calibration(cameras[0][1], config, out_dir=None, jobs=jobs, progress=ctx.obj["progress"])
    with staged_run(out) as stage:
        write_run_files(result, stage)
        if "report" in config.formats:
            from calib.report import build_report_or_reason

            t0 = time.perf_counter()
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


_NO_IMAGES = ("Missing option '--images': give --images DIR (once per camera for a rig), or list the cameras "
              "under cameras: in the config")


def camera_folders(images: tuple[Path, ...], config) -> list[tuple[str, Path]]:
    """(name, folder) per camera: from the --images options (named by their folder), else the config's cameras.

    Raises
    ------
    click.UsageError
        No --images and no cameras in the config, or two folders of the same name.
    """
    if images:
        cameras = [(Path(str(p).rstrip("/")).name or str(p), Path(p)) for p in images]
    elif config.cameras:
        cameras = [(c.name, Path(c.images)) for c in config.cameras]
    else:
        raise click.UsageError(_NO_IMAGES)
    names = [n for n, _ in cameras]
    from calib.config import CAMERA_NAME_RE

    odd = next((n for n in names if not CAMERA_NAME_RE.fullmatch(n)), None)
    if odd is not None and len(cameras) > 1:
        raise click.UsageError(f"the folder name {odd!r} cannot name a camera (letters, digits, _ and -, starting "
                               "with a letter or _); name the cameras under cameras: in the config")
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise click.UsageError(f"two --images folders are both named {dup!r}; name the cameras under cameras: "
                               "in the config (cameras: [{name: left, images: ...}, ...])")
    return cameras


def _run_rig(ctx, cameras, config, *, out_dir: Path, jobs: int, pair_by: str, baselines: bool) -> None:
    import time

    from calib.rig import check_pair_by, run_rig_calibration

    result = run_rig_calibration(cameras, config, out_dir=out_dir, jobs=jobs, progress=ctx.obj["progress"],
                                 pair_by=check_pair_by(pair_by))
    if "report" in config.formats and result.out_dir is not None:
        from calib.report import build_rig_report_or_reason

        t0 = time.perf_counter()
        result.report_error = build_rig_report_or_reason(result.out_dir, baselines=baselines, jobs=jobs,
                                                         progress=ctx.obj["progress"])
        result.timings_s["report"] = time.perf_counter() - t0
    click.echo(result.summary())
    if ctx.obj["verbose"]:
        click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings_s.items()))
