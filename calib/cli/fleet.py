"""``calib fleet``: calibrate every camera of a fleet on a Dask cluster, and summarise the fleet."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import click

from calib.cli.options import build_config, config_option, pattern_option, square_option


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


class _Progress:
    """One line per camera that finishes (and a live line on a terminal): done / failed / running / left."""

    def __init__(self, quiet: bool, tty: bool) -> None:
        self.quiet, self.tty = quiet, tty
        self.dashboard_shown = False
        self.last_line = ""

    def __call__(self, p) -> None:
        if self.quiet:
            return
        if p.dashboard and not self.dashboard_shown:
            click.echo(f"dashboard: {p.dashboard}", err=True)
            self.dashboard_shown = True
        line = (f"cameras: {p.done + p.skipped + p.failed}/{p.total} finished ({p.done} done, {p.skipped} skipped, "
                f"{p.failed} failed), {p.running} running, {p.queued} queued, "
                f"{_duration(p.elapsed_s)} elapsed, ~{_duration(p.left_s)} left")
        if p.last is not None:
            what = f"failed: {p.last.reason}" if p.last.status == "failed" else f"{p.last.status} in {p.last.seconds:.1f} s"
            click.echo(("\r\033[K" if self.tty else "") + f"{p.last.name}: {what}", err=True)
        if self.tty:
            click.echo(f"\r\033[K{line}", err=True, nl=False)
        elif p.last is not None and line != self.last_line:
            click.echo(line, err=True)
        self.last_line = line


@click.command()
@click.option("--cameras", "cameras_root", metavar="ROOT", default=None,
              help="Folder (or fsspec URL) whose every subfolder is one camera.")
@click.option("--manifest", "manifest", metavar="FILE", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="fleet.yaml: camera name -> folder or glob, with per-camera config overrides.")
@config_option
@pattern_option
@square_option
@click.option("--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False, path_type=Path),
              default=Path("fleet-out"), show_default=True, help="out/<camera>/ per camera, fleet.csv, fleet.html.")
@click.option("--workers", metavar="N", type=click.IntRange(min=1), default=None,
              help="Worker processes of the local Dask cluster.  [default: all CPUs]")
@click.option("--scheduler", metavar="ADDRESS", envvar="DASK_SCHEDULER_ADDRESS", default=None,
              help="An existing Dask scheduler, e.g. tcp://host:8786 (or DASK_SCHEDULER_ADDRESS).")
@click.option("--force", is_flag=True, help="Redo cameras already complete for the same config and images.")
@click.option("--time-limit", "time_limit", metavar="SECONDS", type=click.FloatRange(min=0), default=1800.0,
              show_default=True, help="Per-camera wall-clock limit; 0: none.")
@click.option("--no-report", "no_report", is_flag=True, help="Do not build each camera's report.")
@click.option("--baselines", is_flag=True, help="Each camera's report with the baselines' comparison (slower).")
@click.pass_context
def fleet(ctx, cameras_root: str | None, manifest: Path | None, config_path: Path | None, pattern, square_size,
          out_dir: Path, workers: int | None, scheduler: str | None, force: bool, time_limit: float,
          no_report: bool, baselines: bool) -> None:
    """Calibrate a fleet of cameras on a Dask cluster and summarise it.

    Each camera is one `calib run` on a Dask worker (a local cluster by
    default; --scheduler for an existing one) with the same files in
    out/<camera>/, written on this machine as each camera finishes.  Then
    out/fleet.csv and out/fleet.html list every camera's intrinsics with
    1-sigma, the cameras far from the fleet median, the cameras whose
    calibration is not usable and the failures with their reasons.  A
    re-run skips cameras already complete for the same config and images.
    Exit code 1 when any camera failed.

    \b
    Example:
      calib fleet --cameras line3/ --config configs/opencv-9x6-30mm.yaml --out out/ --workers 8
    """
    from calib.errors import CalibError
    from calib.fleet import discover_cameras, load_manifest, run_fleet, write_summary

    if (cameras_root is None) == (manifest is None):
        raise click.UsageError("give one of --cameras ROOT or --manifest FILE")
    config = build_config(config_path, pattern=pattern, square_size=square_size,
                          drop_formats=("report",) if no_report else (), formats_option="--no-report")
    specs = discover_cameras(cameras_root) if cameras_root is not None else load_manifest(manifest)  # type: ignore[arg-type]
    progress = _Progress(ctx.obj["quiet"], sys.stderr.isatty())
    states: list = []
    try:
        states = run_fleet(specs, config, out_dir, scheduler=scheduler, workers=workers, force=force,
                           time_limit_s=time_limit or None, report=not no_report, baselines=baselines,
                           progress=progress, states_out=states)
    finally:
        if progress.tty:
            click.echo("", err=True)
        if states:
            csv_path, html_path, rows = write_summary(out_dir, states)
            n_ok = sum(r.status in ("done", "skipped") for r in rows)
            click.echo(f"{n_ok} of {len(rows)} cameras calibrated, {sum(bool(r.outliers) for r in rows)} flagged as "
                       f"outliers, {sum(r.usable == 'not usable' for r in rows)} not usable, "
                       f"{len(rows) - n_ok} failed or not run")
            for r in rows:
                for o in r.outliers:
                    click.echo(f"  {r.camera}: {o.text}")
                if r.status not in ("done", "skipped"):
                    click.echo(f"  {r.camera}: {r.status}: {r.reason}")
            click.echo(f"wrote {csv_path}\nwrote {html_path}")
    failed = [s for s in states if s.status == "failed"]
    if failed:
        raise CalibError(f"{out_dir / 'fleet.csv'}: {len(failed)} of {len(states)} cameras failed")
