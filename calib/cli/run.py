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
    recursive_option,
    image_source,
    square_option,
)


@click.command()
@click.option("--images", "images", multiple=True, metavar="DIR", type=click.Path(file_okay=True, path_type=Path),
              help="Folder of photos of the board (jpg, png, tif, bmp, pgm; 8/16-bit; grey or colour), or a "
                   "glob in quotes ('photos/*.png'). Give it once per camera to calibrate a rig (the first is "
                   "the reference); or list the cameras under cameras: in the config.")
@recursive_option
@click.option("--frame-step", "frame_step", type=click.IntRange(min=1), default=None, metavar="N",
              help="Video input (--images run.mp4): search every N-th frame for the board.  [default: about "
                   "200 frames spread over the video]")
@click.option("--min-move", "min_move", type=click.FloatRange(min=0.0), default=None, metavar="PX",
              help="Video input: skip a frame whose board corners all moved less than PX pixels from a frame "
                   "already taken (the same pose).  [default: 5]")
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
def run(ctx, images: tuple[Path, ...], recursive: bool, frame_step: int | None, min_move: float | None,
        pair_by: str, config_path: Path | None, out_dir: Path | None, jobs: int,
        backend, method, pattern, square_size, model, coefficients, fix_aspect_ratio, zero_tangent,
        fix_principal_point, board_geometry, camera_name, skip_odd_sizes, ros: bool, no_report: bool, baselines: str,
        no_baselines: bool) -> None:
    """Calibrate a camera, or a rig of cameras, from folders of board photos or a video.

    Reads every image in DIR (with --recursive, its subfolders too; or the
    files a glob matches; or the frames of a video file that show the board
    in new poses, written to OUT/frames), finds and refines the board's corners in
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

    from calib.io.run_folder import RUN_OWNED, publish_run, staged_run
    from calib.io.video import FRAMES_DIR, is_video
    from calib.pipeline import run_calibration, write_run_files

    if not images and (config_path is None or not config_path.is_file()):
        raise click.UsageError(_NO_IMAGES)  # only a config file can list the cameras instead
    source: dict[str, tuple] = {}
    video_file = images[0] if len(images) == 1 and is_video(images[0]) else None
    if video_file is not None and recursive:
        raise click.UsageError("--recursive is for a folder of images, not for a video file")
    if video_file is None and (frame_step is not None or min_move is not None):
        raise click.UsageError("--frame-step and --min-move are for a video file given as --images")
    if video_file is None and len(images) == 1:
        folder, source = image_source(images[0], recursive)
        images = (folder,)
    elif len(images) > 1 and (recursive or any(image_source(p)[1] for p in images)):
        raise click.UsageError("--recursive and a glob in --images are for one camera; for a rig, give one "
                               "folder per camera")
    config = build_config(config_path, pattern=pattern, square_size=square_size, method=method,
                          backend=backend, extra_formats=("ros-yaml",) if ros else (),
                          drop_formats=("report",) if no_report else (),
                          formats_option=" ".join(o for o, on in (("--ros", ros), ("--no-report", no_report)) if on),
                          more=model_overrides(model=model, coefficients=coefficients,
                                               fix_aspect_ratio=fix_aspect_ratio, zero_tangent=zero_tangent,
                                               fix_principal_point=fix_principal_point,
                                               board_geometry=board_geometry, camera_name=camera_name,
                                               skip_odd_sizes=skip_odd_sizes) | source)
    out = out_dir or Path("calib-out")
    which = "none" if no_baselines else baselines
    cameras = camera_folders(images, config)
    if len(cameras) > 1:
        _run_rig(ctx, cameras, config, out_dir=out, jobs=jobs, pair_by=pair_by, baselines=which != "none")
        return
    video = None
    if video_file is not None:
        video = _frames_of(video_file, out, config, frame_step=frame_step, min_move=min_move)
        cameras = [(cameras[0][0], video.folder)]
    # the whole run -- camera files, run.json, the report -- is built aside and published at once, so that
    # an error or Ctrl-C leaves --out as it was, and no file of an earlier run stays beside this one's
    if "report" in config.formats:
        from calib.report.build import start_plotting_warm_up
        from calib.report.figproc import start_figure_process

        # the report's figure process starts and imports matplotlib while the workers detect (else a thread
        # warms matplotlib up here)
        if start_figure_process() is None:
            start_plotting_warm_up()
    ahead = None
    t_ahead = 0.0  # this process's seconds spent handing figures to the figure process: the report's, timed with it
    if "report" in config.formats:
        from calib.report.build import figures_ahead

        ahead = figures_ahead()

    def on_detected(records, size) -> None:
        # the report's coverage is drawn by the figure process while this one calibrates
        nonlocal t_ahead
        from calib.report.build import submit_coverage_ahead

        t = time.perf_counter()
        if ahead is not None:
            submit_coverage_ahead(ahead, records, config.board.pattern, size)
        t_ahead += time.perf_counter() - t

    try:
        result = run_calibration(cameras[0][1], config, out_dir=None, jobs=jobs, progress=ctx.obj["progress"],
                                 also=_refined_baselines(config, which),
                                 on_detected=on_detected if ahead is not None else None)
        if video is not None:
            result.video = video.to_dict()
        t0 = time.perf_counter()
        payload = result.to_record("run")  # run.json's document, the write stage's work (timed with it)
        t_payload = time.perf_counter() - t0
        if ahead is not None:
            from calib.report.build import submit_own_figures

            # and its uncertainty map while the camera files are written and the report's baseline calibrated;
            # the figures reach --out in the report's files alone
            submit_own_figures(ahead, payload)
        t_ahead += time.perf_counter() - t0 - t_payload
        with staged_run(out) as stage:
            write_run_files(result, stage, payload=payload)
            result.timings_s["write"] += t_payload
            if "report" in config.formats:
                from calib.report import build_report_or_reason

                t0 = time.perf_counter() - t_ahead
                result.report_error = build_report_or_reason(stage, baselines=which != "none",
                                                             baseline_set="cheap" if which == "none" else which,
                                                             jobs=jobs, progress=ctx.obj["progress"], folder=out,
                                                             refined=result.refined, ahead=ahead)
                result.timings_s["report"] = time.perf_counter() - t0
                if not result.report_error and (stage / "report.html").is_file():
                    result.files["report"] = stage / "report.html"
            # a video's frames were written to out/frames before the run (they are its images); others' are stale
            publish_run(stage, out, owned=tuple(n for n in RUN_OWNED if n != FRAMES_DIR) if video else RUN_OWNED)
    finally:
        if ahead is not None:  # a run stopped before its report took them: the figure process stops drawing them
            ahead.close()
    result.out_dir = out
    result.files = {fmt: out / path.name for fmt, path in result.files.items()}
    if video is not None:
        click.echo(_video_line(video))
    click.echo(result.summary())
    if "report" in result.files:
        _echo_usability(out / "report.json")
    if ctx.obj["verbose"]:
        click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings_s.items()))


def _refined_baselines(config, which: str) -> tuple[str, ...]:
    """The report's baselines that the detection's workers refine too, on the image they read (none without a
    report): those that start from the board finder's coarse corners, on a chessboard."""
    if "report" not in config.formats or which == "none" or config.board.type != "chessboard":
        return ()
    from calib.report.compare import REFINES_COARSE, baseline_methods

    if config.detector.method not in REFINES_COARSE:
        return ()
    return tuple(m for m in baseline_methods(config.detector.method, which) if m in REFINES_COARSE)


def _frames_of(video_file: Path, out: Path, config, *, frame_step, min_move):
    """The frames of a video that show the board in new poses, written to ``out/frames`` (:mod:`calib.io.video`)."""
    from calib.detect import cb_flags
    from calib.errors import ConfigError
    from calib.io.video import MIN_MOVE_PX, extract_video_frames

    if config.board.type != "chessboard":
        raise ConfigError(f"{video_file}: video input needs a chessboard (board.type: chessboard)")
    return extract_video_frames(video_file, out, config.board.pattern, step=frame_step,
                                min_move_px=MIN_MOVE_PX if min_move is None else min_move,
                                flags=cb_flags(config.detector.flags))


def _video_line(video) -> str:
    skipped = ", ".join(f"{n} {why}" for why, n in video.skipped.items()) or "none skipped"
    return (f"video: {video.source}: {len(video.frames)} frames taken of {video.n_frames} "
            f"(every {video.step}-th searched; {skipped}), written to {video.folder}")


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
