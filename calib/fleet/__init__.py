"""Fleet calibration: hundreds of cameras, one command, one summary, on a Dask cluster.

* :mod:`calib.fleet.manifest` -- which cameras, where their images are;
* :mod:`calib.fleet.tasks` -- one camera as a Dask task (runs on a worker);
* :mod:`calib.fleet.runner` -- submit, collect, write each camera's folder here, resume;
* :mod:`calib.fleet.summary` -- fleet.csv, outliers against the fleet, usability;
* :mod:`calib.fleet.html` -- fleet.html.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from calib.fleet.manifest import CameraSpec, discover_cameras, load_manifest
from calib.fleet.runner import CameraState, FleetProgress, run_fleet

__all__ = ["CameraSpec", "CameraState", "FleetProgress", "discover_cameras", "load_manifest", "run_fleet",
           "write_summary"]


def write_summary(out_dir: str | Path, states: list[CameraState]) -> tuple[Path, Path, list[Any]]:
    """Write ``out/fleet.csv`` and ``out/fleet.html`` (each atomically) for the cameras' states.

    Returns
    -------
    (Path, Path, list of CameraRow)
    """
    from calib.fleet.html import fleet_html
    from calib.fleet.summary import camera_rows, fleet_csv
    from calib.io.atomic import atomic_open

    out = Path(out_dir)
    rows = camera_rows(out, states)
    with atomic_open(out / "fleet.csv") as f:
        f.write(fleet_csv(rows))
    with atomic_open(out / "fleet.html") as f:
        f.write(fleet_html(rows))
    return out / "fleet.csv", out / "fleet.html", rows
