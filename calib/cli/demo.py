"""``calib demo``: the whole pipeline on synthetic photos with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from calib.cli.options import backend_option, jobs_option, method_option


@click.command()
@click.option("--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False, path_type=Path),
              default=Path("calib-demo"), show_default=True, help="Where the images and results go.")
@click.option("--views", "n_views", type=click.IntRange(min=3), default=None,
              help="Number of synthetic photos (frames with --stereo).  [default: 20; 16 with --stereo]")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the poses and the noise.")
@click.option("--stereo", is_flag=True,
              help="A two-camera rig instead (different intrinsics, 12 cm apart, turned 3 deg): prints the "
                   "recovered R, T and intrinsics against the true ones.")
@jobs_option
@backend_option
@method_option
@click.pass_context
def demo(ctx, out_dir: Path, n_views: int | None, seed: int, stereo: bool, jobs: int, backend, method) -> None:
    """Calibrate a synthetic camera whose truth is known; no data needed.

    Renders photos of a 9x6 board (25 mm squares) seen by a 1280x960 camera
    with barrel distortion, blur and noise, runs the whole pipeline on them,
    and prints the recovered intrinsics next to the true ones.

    \b
    Example:
      calib demo --out demo/ --jobs 2
      calib demo --stereo --views 16 --out demo-stereo/
    """
    if stereo:
        from calib.demo_stereo import run_stereo_demo

        rig = run_stereo_demo(out_dir, n_frames=n_views or 16, jobs=jobs, backend=backend, method=method, seed=seed,
                              progress=ctx.obj["progress"])
        click.echo(rig.summary())
        if ctx.obj["verbose"]:
            click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in rig.run.timings_s.items()))
        return
    from calib.demo import run_demo

    result = run_demo(out_dir, n_views=n_views or 20, jobs=jobs, backend=backend, method=method, seed=seed,
                      progress=ctx.obj["progress"])
    click.echo(result.summary())
    if ctx.obj["verbose"]:
        click.echo("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in result.run.timings_s.items()))
