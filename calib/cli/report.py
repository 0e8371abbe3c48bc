"""``calib report``: rebuild a finished run's report from its files, without detecting again."""

from __future__ import annotations

from pathlib import Path

import click

from calib.cli.options import echo_report, report_jobs_option


@click.command()
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(file_okay=False, path_type=Path))
@click.option("--no-baselines", "no_baselines", is_flag=True,
              help="Report the run's own detector alone, leaving out the stored baselines.")
@report_jobs_option
@click.pass_context
def report(ctx, run_dir: Path, no_baselines: bool, jobs: int) -> None:
    """Rebuild report.html, report.md and report.json in RUN_DIR.

    For a rig run (RUN_DIR/rig.json), rebuilds each camera's report in
    RUN_DIR/<camera>/ and RUN_DIR/rig_report.html.  Reads the run's
    run.json and the baselines' corners stored in
    RUN_DIR/compare/ by calib run or calib compare; nothing is detected
    again (the hold-out calibrations are redone, in --jobs processes).

    \b
    Example:
      calib report calib-out/
    """
    from calib.report import build_report

    if (run_dir / "rig.json").exists():  # a rig run: each camera's report and the rig section
        from calib.report import build_rig_report

        files = build_rig_report(run_dir, baselines=not no_baselines, detect=False, jobs=jobs,
                                 progress=ctx.obj["progress"])
        for path in files.values():
            click.echo(f"wrote {path}")
        return
    result = build_report(run_dir, baselines=not no_baselines, detect=False, jobs=jobs,
                          progress=ctx.obj["progress"])
    echo_report(ctx, result)
