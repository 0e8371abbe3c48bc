"""``python -m calib.fleet.child JOB.json``: one camera in a process of its own (see :mod:`calib.fleet.tasks`).

Reads the job, runs :func:`calib.fleet.tasks.calibrate_folder`, and writes
``{"status", "reason", "timings_s"}`` to the result file named in the job.
A watchdog thread ends the process when its parent (the Dask worker) dies,
so a killed worker leaves no orphan calibrating behind it.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(3)


def main(argv: list[str]) -> int:
    from calib.errors import CalibError
    from calib.fleet.tasks import calibrate_folder, job_from_dict

    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    doc = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    job = job_from_dict(doc["job"])
    try:
        timings = calibrate_folder(job, Path(doc["image_dir"]), Path(doc["out_dir"]))
        status, reason = "done", ""
    except CalibError as exc:
        status, reason, timings = "failed", str(exc), {}
    except Exception as exc:  # noqa: BLE001 - reported as the camera's reason
        status, reason, timings = "failed", f"{job.source}: {type(exc).__name__}: {exc}", {}
    tmp = Path(doc["result"] + ".tmp")
    tmp.write_text(json.dumps({"status": status, "reason": reason, "timings_s": timings}), encoding="utf-8")
    os.replace(tmp, doc["result"])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
