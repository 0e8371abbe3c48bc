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

    Reads the run's run.json and the baselines' corners stored in
    RUN_DIR/compare/ by calib run or calib compare; nothing is detected
    again (the hold-out calibrations are redone, in --jobs processes).

    \b
    Example:
      calib report calib-out/
    """
    from calib.report import build_report

    result = build_report(run_dir, baselines=not no_baselines, detect=False, jobs=jobs,
                          progress=ctx.obj["progress"])
    echo_report(ctx, result)
