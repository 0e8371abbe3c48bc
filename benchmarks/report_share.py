"""The report's share of a default `calib run`, in wall and CPU seconds, on the real sets (issue 12).

    uv run python benchmarks/report_share.py --out /work/out-x/share [--runs 3] [--src DIR] [--tag T]

Runs ``calib -v run --images SET --pattern P --square-size "1 mm" --out OUT -j 2`` (udacity with
``--skip-odd-sizes``) on bouguet (``opencv-bouguet-stereo-640x480/left`` 9x6), udacity
(``udacity-carnd-camera_cal-1280x720/images`` 9x6) and southeastleo (``southeastleo-stereo-752x480/left``
11x8), `--runs` times each, and prints one table row per run and the medians:

- wall seconds per stage and the share, report / (detect + calibrate + write + report), from the
  ``time:`` line;
- report CPU: user + system seconds of the ``calib`` process and of its live children (the figure
  process) while ``build_report_or_reason`` runs, and how it splits between the two;
- CPU before the report: the run's CPU seconds (its process, the detection's workers, the figure
  process) up to the report, i.e. detect + calibrate + write (since s12q this includes the figures the figure
  process draws ahead, during the write);
- run CPU: the two added, the run's CPU seconds to the end of its report.

`--src DIR` runs another source tree of calib (``PYTHONPATH=DIR``, e.g. a ``git archive`` of an older
commit) with this environment, for before/after pairs.  Each run is a fresh process; the numba cache
should be warm (run once first).  On a shared machine the wall times swing: compare CPU seconds, and
pairs run back to back.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

# what the ``calib`` console script imports at its top level; a process the run spawns (``multiprocessing``'s
# spawn and forkserver start methods) runs the main module's top level again, so it is paid here as there
import calib.cli  # noqa: F401, E402

DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SETS = {
    "bouguet": ("opencv-bouguet-stereo-640x480/left", ["--pattern", "9x6"]),
    "udacity": ("udacity-carnd-camera_cal-1280x720/images", ["--pattern", "9x6", "--skip-odd-sizes"]),
    "southeastleo": ("southeastleo-stereo-752x480/left", ["--pattern", "11x8"]),
}


def _cpu(children: bool) -> float:
    import psutil

    me = psutil.Process()
    procs = [me] + (me.children(recursive=True) if children else [])
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system + (t.children_user + t.children_system if children else 0.0)
        except psutil.Error:
            pass
    return total


def _one(args: list[str]) -> None:
    """In the child: `calib` with the report wrapped, then a ``CPU {...}`` line."""
    import calib.report as report

    build = report.build_report_or_reason
    rec: dict[str, float] = {}

    def wrapped(*a, **k):
        rec["all0"], rec["self0"] = _cpu(True), _cpu(False)
        try:
            return build(*a, **k)
        finally:
            rec["all1"], rec["self1"] = _cpu(True), _cpu(False)

    report.build_report_or_reason = wrapped  # type: ignore[assignment]
    from calib.cli import main

    sys.argv = ["calib", *args]
    try:
        main()
    finally:
        if rec:
            print("CPU " + json.dumps({"report": rec["all1"] - rec["all0"], "report_own": rec["self1"] - rec["self0"],
                                       "before_report": rec["all0"]}), flush=True)


def _run(name: str, data: Path, out: Path, src: Path | None) -> dict:
    folder, options = SETS[name]
    args = ["-v", "run", "--images", str(data / folder), *options, "--square-size", "1 mm", "--out", str(out),
            "-j", "2"]
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    load0 = os.getloadavg()[0]
    text = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one", *args], capture_output=True, text=True, env=env,
                          cwd=src or None, check=True).stdout
    t = {k: float(v) for k, v in re.findall(r"(\w+) ([\d.]+) s", re.search(r"time: (.*)", text).group(1))}
    cpu = json.loads(re.search(r"CPU (\{.*\})", text).group(1))
    total = t["detect"] + t["calibrate"] + t["write"] + t["report"]
    return {"set": name, **t, "share": 100 * t["report"] / total, **{f"cpu_{k}": v for k, v in cpu.items()},
            "load": f"{load0:.1f}-{os.getloadavg()[0]:.1f}"}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--one":
        _one(sys.argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the run folders")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--src", type=Path, default=None, help="another calib source tree to run")
    parser.add_argument("--tag", default="run", help="name of this version in the tables")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--sets", nargs="+", choices=list(SETS), default=list(SETS))
    opts = parser.parse_args()
    opts.out, opts.data = opts.out.resolve(), opts.data.resolve()
    rows = []
    for name in opts.sets:
        for i in range(opts.runs):
            rows.append(_run(name, opts.data, opts.out / f"{opts.tag}{i + 1}-{name}", opts.src))
            time.sleep(1)
    print("| set | run | detect s | calibrate s | write s | report s | share % | report CPU s | calib's process / "
          "figure process | CPU s before the report | run CPU s | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, r in enumerate(rows):
        print(f"| {r['set']} | {opts.tag}{i % opts.runs + 1} | {r['detect']:.2f} | {r['calibrate']:.2f} | "
              f"{r['write']:.2f} | {r['report']:.2f} | {r['share']:.1f} | {r['cpu_report']:.2f} | "
              f"{r['cpu_report_own']:.2f} / {r['cpu_report'] - r['cpu_report_own']:.2f} | {r['cpu_before_report']:.2f} "
              f"| {r['cpu_before_report'] + r['cpu_report']:.2f} | {r['load']} |")
    print()
    print("| set | median report s | median share % | median report CPU s | median CPU s before the report | "
          "median run CPU s |")
    print("|---|---|---|---|---|---|")
    for name in opts.sets:
        sel = [r for r in rows if r["set"] == name]
        for r in sel:
            r["cpu_run"] = r["cpu_before_report"] + r["cpu_report"]
        med = {k: statistics.median(r[k] for r in sel)
               for k in ("report", "share", "cpu_report", "cpu_before_report", "cpu_run")}
        print(f"| {name} | {med['report']:.2f} | {med['share']:.1f} | {med['cpu_report']:.2f} | "
              f"{med['cpu_before_report']:.2f} | {med['cpu_run']:.2f} |")


if __name__ == "__main__":
    main()
