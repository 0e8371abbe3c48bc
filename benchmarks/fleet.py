"""Fleet calibration on Dask: accuracy over a synthetic fleet, and scaling from 1 to 2 workers.

Accuracy: a fleet of ``--cameras`` (24) cameras of one model (640x480, 60 deg,
:data:`calib.fleet.synthetic.SPREAD` of focal length, principal point, k1,
k2), ``--views`` (8) views each, rendered by :mod:`calib.synth`; cam05 has a
shifted sensor, cam11 a focus error, cam17 no usable views.  Checked: every
calibrated camera's fx fy cx cy k1 k2 within 3 of its reported 1-sigma of its
truth; cam05 and cam11 flagged; cam17 failed with its reason; nothing else
flagged.

Scaling: the first ``--scaling-cameras`` (21) good cameras, calibrated again
(``force``) on a local cluster of 1 and of 2 worker processes, each after an
untimed warm-up run of 2 cameras per worker (the helper processes started).  Reported:
throughput (cameras per minute), its ratio; the scheduler's overhead per
camera, ``(wall x workers - sum of the cameras' own task times) / cameras``
(it includes the idle tail when the cameras do not divide evenly, and the
client's writing of the files), against the mean camera time; the in-task
overhead, the task's time less the run's stages (fetching, the child
process's start, reading the outputs back); the peak resident memory of each
worker process and of the per-camera child processes.

The machine's load average is printed with the numbers: on a shared 2-core
machine the scaling ratio is bounded by what the other processes leave.

Usage::

    uv run python benchmarks/fleet.py                       # ~10 min on 2 cores
    uv run python benchmarks/fleet.py --cameras 12 --scaling-cameras 4 --out benchmarks/results/fleet.md
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import tempfile
import time
from pathlib import Path

from calib.config import parse_config
from calib.fleet import discover_cameras, run_fleet, write_summary
from calib.fleet.synthetic import FLEET_BOARD, make_fleet, render_fleet

DEFECTS = {5: "shifted sensor", 11: "focus error", 17: "no views"}
CHECKED = ("fx", "fy", "cx", "cy", "k1", "k2")


def _peak_rss_mb() -> dict[str, float]:
    """Peak resident memory of this worker process and of its live camera helper processes, MB."""
    import resource

    from calib.fleet import tasks

    helpers = []
    for pid in tasks.helper_pids():
        try:
            status = Path(f"/proc/{pid}/status").read_text()
            helpers.append(int(next(l for l in status.splitlines() if l.startswith("VmHWM")).split()[1]) / 1024.0)
        except (OSError, StopIteration):
            pass
    return {"self": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "children": max(helpers + [resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0])}


def accuracy(root: Path, out: Path, truths, workers: int, report: bool) -> tuple[list[str], bool]:
    config = parse_config({"board": FLEET_BOARD})
    t0 = time.perf_counter()
    states = run_fleet(discover_cameras(root), config, out, workers=workers, force=True, report=report,
                       time_limit_s=900)
    wall = time.perf_counter() - t0
    _, _, rows = write_summary(out, states)
    by = {r.camera: r for r in rows}
    lines = [f"fleet of {len(truths)} cameras, {workers} workers: {wall:.0f} s wall", "",
             "| camera | defect | status | worst |error|/sigma (param) | flagged |", "|---|---|---|---|---|"]
    ok = True
    expect_flag = {t.name for t in truths if t.defect in ("shifted sensor", "focus error")}
    for t in truths:
        r = by[t.name]
        worst, worst_name = math.nan, ""
        if r.params:
            ratios = {n: abs(r.params[n][0] - t.truth[n]) / r.params[n][1] for n in CHECKED}
            worst_name = max(ratios, key=lambda n: ratios[n])
            worst = ratios[worst_name]
            ok &= worst <= 3.0
        flagged = "; ".join(o.text for o in r.outliers)
        if t.defect == "no views":
            ok &= r.status == "failed"
        else:
            ok &= r.status == "done"
        ok &= bool(r.outliers) == (t.name in expect_flag)
        shown = f"{worst:.2f} ({worst_name})" if math.isfinite(worst) else "-"
        lines.append(f"| {t.name} | {t.defect or '-'} | {r.status}{': ' + r.reason if r.reason else ''} | "
                     f"{shown} | {flagged or '-'} |")
    return lines, ok


def scaling(root: Path, names: list[str], work: Path, workers_list=(1, 2), time_limit: float | None = 900):
    from distributed import Client, LocalCluster

    config = parse_config({"board": FLEET_BOARD, "output": {"formats": ["opencv-yaml", "corners-vnl", "json"]}})
    specs = [s for s in discover_cameras(root) if s.name in names]
    results = {}
    for n in workers_list:
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0") as lc, \
                Client(lc) as client:
            # warm-up, untimed: every worker thread's helper process started, calib imported
            run_fleet(specs[: 2 * n], config, work / f"warm{n}", client=client, force=True, time_limit_s=time_limit,
                      report=False)
            t0 = time.perf_counter()
            states = run_fleet(specs, config, work / f"w{n}", client=client, force=True, time_limit_s=time_limit,
                               report=False)
            wall = time.perf_counter() - t0
            mem = client.run(_peak_rss_mb)
        task_s = sum(s.seconds for s in states)
        stage_s = sum(sum(json.loads((work / f"w{n}" / s.name / "run.json").read_text())["fleet"]["seconds"].values())
                      for s in states if s.status == "done")
        results[n] = {"wall_s": wall, "cameras": len(states), "done": sum(s.status == "done" for s in states),
                      "task_s": task_s, "per_min": 60.0 * len(states) / wall,
                      "overhead_s": (wall * n - task_s) / len(states), "mean_camera_s": task_s / len(states),
                      "in_task_s": (task_s - stage_s) / len(states),
                      "worker_rss_mb": max(m["self"] for m in mem.values()),
                      "child_rss_mb": max(m["children"] for m in mem.values())}
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cameras", type=int, default=24)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scaling-cameras", type=int, default=21)
    ap.add_argument("--report", action="store_true", help="Build each camera's report in the accuracy run.")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="Render into (and keep) this folder.")
    ap.add_argument("--out", type=Path, default=None, help="Write the results as Markdown here.")
    args = ap.parse_args()

    work = args.keep or Path(tempfile.mkdtemp(prefix="calib-fleet-bench-"))
    root = work / "cameras"
    truths = make_fleet(args.cameras, seed=0, defects={k: v for k, v in DEFECTS.items() if k < args.cameras})
    t0 = time.perf_counter()
    if not root.exists():
        render_fleet(root, truths, n_views=args.views, seed=0, jobs=2)
    lines = [f"# Fleet benchmark ({datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC)", "",
             f"`uv run python benchmarks/fleet.py --cameras {args.cameras} --views {args.views} "
             f"--workers {args.workers} --scaling-cameras {args.scaling_cameras}`; {os.cpu_count()} CPUs, "
             f"load average at start {os.getloadavg()[0]:.1f}; rendering {time.perf_counter() - t0:.0f} s.", ""]
    ok = True
    if not args.skip_accuracy:
        acc, ok = accuracy(root, work / "out", truths, args.workers, args.report)
        lines += ["## Accuracy", ""] + acc + ["", f"**{'PASS' if ok else 'FAIL'}**: every camera within 3 sigma "
                                              f"of its truth, the two defective flagged, the broken one failed, "
                                              f"nothing else flagged.", ""]
    names = [t.name for t in truths if not t.defect][: args.scaling_cameras]
    sc = scaling(root, names, work) if names else {}
    lines += [] if not sc else ["## Scaling", "", f"load average before scaling {os.getloadavg()[0]:.1f}", "",
              "| workers | wall s | cameras/min | mean camera s | scheduler overhead s/camera | overhead % "
              "| in-task overhead s/camera | worker RSS MB | child RSS MB |", "|---|---|---|---|---|---|---|---|---|"]
    for n, r in sc.items():
        lines.append(f"| {n} | {r['wall_s']:.1f} | {r['per_min']:.2f} | {r['mean_camera_s']:.2f} | "
                     f"{r['overhead_s']:.2f} | {100 * r['overhead_s'] / r['mean_camera_s']:.1f} | {r['in_task_s']:.2f} | "
                     f"{r['worker_rss_mb']:.0f} | {r['child_rss_mb']:.0f} |")
    if 1 in sc and 2 in sc:
        ratio = sc[2]["per_min"] / sc[1]["per_min"]
        lines += ["", f"throughput 2 workers / 1 worker: **{ratio:.2f}x** (target >= 1.8x)"]
    text = "\n".join(lines) + "\n"
    print(text)
    (work / "fleet-bench.json").write_text(json.dumps(sc, indent=1))
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
