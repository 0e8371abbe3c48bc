"""The ``calib`` command: one module per command, errors translated once, here.

Exit codes: 0 success; 1 a data problem (unreadable or invalid input, a
calibration that cannot be done), printed as ``Error: path: problem``; 2 a
usage mistake (unknown option, bad option value), printed by click; 130
interrupted by Ctrl-C (nothing half-written is left behind).
"""

from __future__ import annotations

import logging
import sys

import click

from calib.errors import CalibError

EXIT_DATA = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class _CalibGroup(click.Group):
    """Translates calib's errors into exit codes, once for every command."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except CalibError as exc:
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(EXIT_DATA)
        except KeyboardInterrupt:
            click.echo("\nInterrupted; no output was left half-written.", err=True)
            ctx.exit(EXIT_INTERRUPTED)


class _ClickHandler(logging.Handler):
    """``warning: path: problem`` lines on whatever stderr is current (click's test runner swaps it)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            click.echo(f"{record.levelname.lower()}: {record.getMessage()}", err=True)
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


def _setup_logging(verbose: int, quiet: bool) -> None:
    logger = logging.getLogger("calib")
    if not any(isinstance(h, _ClickHandler) for h in logger.handlers):
        logger.addHandler(_ClickHandler())
    logger.setLevel(logging.ERROR if quiet else (logging.INFO if verbose else logging.WARNING))


def _print_version(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    """``--version``; importlib.metadata is read only then (it slows every start-up by ~50 ms)."""
    if not value or ctx.resilient_parsing:
        return
    import calib

    click.echo(f"calib {calib.__version__}")
    ctx.exit()


@click.group(cls=_CalibGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.option("--version", "-V", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Show the version and exit.")
@click.option("--verbose", "-v", count=True, help="Say more (per-stage timings).")
@click.option("--quiet", "-q", is_flag=True, help="Only errors; no progress bar or warnings.")
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """Checkerboard camera calibration with sub-pixel-edge corners.

    Finds the board's inner corners in every photo, calibrates the camera
    with OpenCV or mrcal, and writes camera.yaml (OpenCV FileStorage), an
    optional ROS camera_info.yaml, mrcal's .cameramodel, corners.vnl and a
    run.json with every image's corners and residuals.

    \b
    Exit codes: 0 done; 1 data problem (bad image folder, config or
    calibration); 2 usage mistake; 130 interrupted.

    \b
    Try it without any data:
      calib demo
    """
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose
    ctx.obj["quiet"] = quiet
    ctx.obj["progress"] = (not quiet) and sys.stderr.isatty()
    _setup_logging(verbose, quiet)


from calib.cli import demo as _demo  # noqa: E402  (commands register themselves on main)
from calib.cli import detect as _detect  # noqa: E402
from calib.cli import run as _run  # noqa: E402
from calib.cli import compare as _compare  # noqa: E402
from calib.cli import report as _report  # noqa: E402
from calib.cli import fleet as _fleet  # noqa: E402

main.add_command(_run.run)
main.add_command(_detect.detect)
main.add_command(_demo.demo)
main.add_command(_report.report)
main.add_command(_compare.compare)
main.add_command(_fleet.fleet)

__all__ = ["main", "EXIT_DATA", "EXIT_USAGE", "EXIT_INTERRUPTED"]
