"""``python -m calib.fleet.child JOB.json`` or ``--serve``: cameras in a process of their own (see :mod:`calib.fleet.tasks`).

Reads a job, runs :func:`calib.fleet.tasks.calibrate_folder`, and writes
``{"status", "reason", "timings_s", "cpu_s"}`` to the result file named in the job.
With ``--serve`` it reads one job file name per line from stdin and answers
``done`` on stdout after each, until stdin closes.
A watchdog thread ends the process when its parent (the Dask worker) dies,
so a killed worker leaves no orphan calibrating behind it.
"""

from __future__ import annotations

import json
import os
import signal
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
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    # Ctrl-C at a terminal reaches the whole process group: the fleet's client handles it and the worker's
    # end ends this process (above).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from calib.fleet.tasks import one_core

    one_core()
    if argv[:1] != ["--serve"]:
        return run_one(argv[0])
    answers = os.fdopen(os.dup(1), "w")  # the protocol's own channel; anything printed goes to stderr
    os.dup2(2, 1)
    for line in sys.stdin:
        run_one(line.strip())
        answers.write("done\n")
        answers.flush()
    return 0


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its finished children (the board search's forks)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run_one(job_path: str) -> int:
    """Run the camera of one job file and write its result file."""
    from calib.errors import CalibError
    from calib.fleet.tasks import calibrate_folder, job_from_dict

    doc = json.loads(Path(job_path).read_text(encoding="utf-8"))
    job = job_from_dict(doc["job"])
    cpu0 = _cpu_s()
    try:
        timings = calibrate_folder(job, Path(doc["image_dir"]), Path(doc["out_dir"]))
        status, reason = "done", ""
    except CalibError as exc:
        status, reason, timings = "failed", str(exc), {}
    except Exception as exc:  # noqa: BLE001 - reported as the camera's reason
        status, reason, timings = "failed", f"{job.source}: {type(exc).__name__}: {exc}", {}
    tmp = Path(doc["result"] + ".tmp")
    tmp.write_text(json.dumps({"status": status, "reason": reason, "timings_s": timings, "cpu_s": _cpu_s() - cpu0}),
                   encoding="utf-8")
    os.replace(tmp, doc["result"])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
