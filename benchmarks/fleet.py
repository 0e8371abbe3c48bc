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

``--scaling`` runs only the scaling part, on 12 defect-free cameras (an
even number: no idle tail), with the CPU accounting of :func:`scaling`; it
takes ~2-3 min on a quiet 2-core machine.

Usage::

    uv run python benchmarks/fleet.py                       # ~10 min on 2 cores
    uv run python benchmarks/fleet.py --scaling             # the scaling table only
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

import numpy as np

from calib.config import parse_config
from calib.fleet import discover_cameras, run_fleet, write_summary
from calib.fleet.synthetic import FLEET_BOARD, make_fleet, render_fleet

DEFECTS = {5: "shifted sensor", 11: "focus error", 17: "no views"}
CHECKED = ("fx", "fy", "cx", "cy", "k1", "k2")
P_CAMERA_BEYOND_3 = 0.0125
"""Chance that an honestly calibrated camera of this model has at least one of the six |z| above 3: six
correlated normal z (fx with fy, k1 with k2), simulated with the correlations measured by
``benchmarks/fleet_sigma.py`` (see benchmarks/results/fleet_sigma.md)."""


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
    zs: list[list[float]] = []
    expect_flag = {t.name for t in truths if t.defect in ("shifted sensor", "focus error")}
    for t in truths:
        r = by[t.name]
        worst, worst_name = math.nan, ""
        if r.params:
            ratios = {n: abs(r.params[n][0] - t.truth[n]) / r.params[n][1] for n in CHECKED}
            if not t.defect:
                zs.append([(r.params[n][0] - t.truth[n]) / r.params[n][1] for n in CHECKED])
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
    if zs:
        z = np.array(zs)
        beyond = int(np.sum(np.abs(z).max(axis=1) > 3))
        lines += ["", f"(estimate - truth) / sigma over the {len(z)} calibrated cameras without a defect: standard "
                      f"deviation per parameter " + ", ".join(f"{n} {v:.2f}" for n, v in zip(CHECKED, z.std(axis=0)))
                  + f" (honest sigmas: 1, +-{1 / np.sqrt(2 * len(z)):.2f}); pooled {z.std():.2f}; cameras with a "
                    f"|z| > 3: {beyond} of {len(z)}, expected {len(z) * P_CAMERA_BEYOND_3:.2f} with honest sigmas "
                    f"(P(a camera has one) = {P_CAMERA_BEYOND_3:.3f}, `benchmarks/fleet_sigma.py`)."]
    return lines, ok


def _worker_cpu_s() -> float:
    """CPU seconds (user + system) of this Dask worker process so far (not its helper processes)."""
    t = os.times()
    return t.user + t.system


class _LoadSampler:
    """The 1-minute load average, sampled every second in a thread while a run lasts: its mean and max."""

    def __init__(self) -> None:
        import threading

        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(1.0)

    def __enter__(self) -> "_LoadSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def scaling(root: Path, names: list[str], work: Path, workers_list=(1, 2), time_limit: float | None = 900):
    """Each worker count on its own local cluster: wall and CPU accounting of the same cameras.

    CPU: each camera's helper process reports its own CPU time (user + system,
    with its children), and each worker's own CPU (fetching, reading outputs
    back, Dask) is read before and after.  ``cores`` = total camera CPU / wall
    is how much of the machine the run got; ``wall/CPU`` per camera is > 1
    when a camera had to share its core with other processes.  The 2-to-1
    throughput ratio is then ``cores(2) / cores(1) x cpu_per_camera(1) /
    cpu_per_camera(2)``: what the other processes left, times how much the
    cameras slowed each other (memory bandwidth, caches).
    """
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
            load0 = os.getloadavg()[0]
            wcpu0 = client.run(_worker_cpu_s)
            c0 = time.process_time()
            with _LoadSampler() as load:
                t0 = time.perf_counter()
                states = run_fleet(specs, config, work / f"w{n}", client=client, force=True,
                                   time_limit_s=time_limit, report=False)
                wall = time.perf_counter() - t0
            client_cpu = time.process_time() - c0
            wcpu1 = client.run(_worker_cpu_s)
            mem = client.run(_peak_rss_mb)
        task_s = sum(s.seconds for s in states)
        cpu_s = sum(s.cpu_s for s in states)
        stage_s = sum(sum(json.loads((work / f"w{n}" / s.name / "run.json").read_text())["fleet"]["seconds"].values())
                      for s in states if s.status == "done")
        k = len(states)
        results[n] = {"wall_s": wall, "cameras": k, "done": sum(s.status == "done" for s in states),
                      "task_s": task_s, "per_min": 60.0 * k / wall,
                      "overhead_s": (wall * n - task_s) / k, "mean_camera_s": task_s / k,
                      "in_task_s": (task_s - stage_s) / k,
                      "cpu_per_camera_s": cpu_s / k, "wall_per_cpu": task_s / cpu_s, "cores": cpu_s / wall,
                      "worker_cpu_per_camera_s": sum(wcpu1[a] - wcpu0[a] for a in wcpu1) / k,
                      "client_cpu_per_camera_s": client_cpu / k,
                      "load_before": load0, "load_mean": float(sum(load.samples) / max(len(load.samples), 1)),
                      "load_max": max(load.samples, default=load0),
                      "worker_rss_mb": max(m["self"] for m in mem.values()),
                      "child_rss_mb": max(m["children"] for m in mem.values())}
    return results


def scaling_lines(sc: dict) -> list[str]:
    """The scaling tables and the ratio's decomposition, as Markdown lines."""
    lines = ["## Scaling", "",
             "| workers | cameras | wall s | cameras/min | mean camera wall s | camera CPU s | wall/CPU per camera "
             "| cores used | load avg before / mean / max |", "|---|---|---|---|---|---|---|---|---|"]
    for n, r in sc.items():
        lines.append(f"| {n} | {r['cameras']} | {r['wall_s']:.1f} | {r['per_min']:.2f} | {r['mean_camera_s']:.2f} | "
                     f"{r['cpu_per_camera_s']:.2f} | {r['wall_per_cpu']:.2f} | {r['cores']:.2f} | "
                     f"{r['load_before']:.1f} / {r['load_mean']:.1f} / {r['load_max']:.1f} |")
    lines += ["", "| workers | scheduler overhead s/camera | overhead % of a camera | in-task overhead s/camera "
              "| worker CPU s/camera | client CPU s/camera | worker RSS MB | helper RSS MB |",
              "|---|---|---|---|---|---|---|---|"]
    for n, r in sc.items():
        lines.append(f"| {n} | {r['overhead_s']:.2f} | {100 * r['overhead_s'] / r['mean_camera_s']:.1f} | "
                     f"{r['in_task_s']:.2f} | {r['worker_cpu_per_camera_s']:.3f} | {r['client_cpu_per_camera_s']:.3f} | "
                     f"{r['worker_rss_mb']:.0f} | {r['child_rss_mb']:.0f} |")
    if 1 in sc and 2 in sc:
        a, b = sc[1], sc[2]
        ratio = b["per_min"] / a["per_min"]
        lines += ["", f"throughput 2 workers / 1 worker: **{ratio:.2f}x** (target >= 1.8x) = cores used "
                      f"{b['cores']:.2f} / {a['cores']:.2f} ({b['cores'] / a['cores']:.2f}x) x camera CPU "
                      f"{a['cpu_per_camera_s']:.2f} / {b['cpu_per_camera_s']:.2f} s "
                      f"({a['cpu_per_camera_s'] / b['cpu_per_camera_s']:.2f}x); in CPU terms (cameras per CPU "
                      f"second) the two runs differ by {abs(1 - a['cpu_per_camera_s'] / b['cpu_per_camera_s']) * 100:.0f} %."]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cameras", type=int, default=24)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0, help="Seed of the accuracy fleet (its cameras and renders).")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scaling-cameras", type=int, default=None,
                    help="Cameras of the scaling runs (default 21; 12 with --scaling).")
    ap.add_argument("--scaling", action="store_true",
                    help="Only the scaling runs, on a fleet of defect-free cameras (~2-3 min on a quiet machine).")
    ap.add_argument("--report", action="store_true", help="Build each camera's report in the accuracy run.")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="Render into (and keep, and reuse) this folder.")
    ap.add_argument("--out", type=Path, default=None, help="Write the results as Markdown here.")
    args = ap.parse_args()

    work = args.keep or Path(tempfile.mkdtemp(prefix="calib-fleet-bench-"))
    root = work / ("scaling-cameras" if args.scaling else "cameras")
    n_scaling = args.scaling_cameras if args.scaling_cameras is not None else (12 if args.scaling else 21)
    if args.scaling:
        truths = make_fleet(n_scaling, seed=1)
    else:
        truths = make_fleet(args.cameras, seed=args.seed, defects={k: v for k, v in DEFECTS.items() if k < args.cameras})
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    if not root.exists():
        render_fleet(root, truths, n_views=args.views, seed=0 if args.scaling else args.seed, jobs=2)
    command = ("--scaling" + (f" --scaling-cameras {n_scaling}" if n_scaling != 12 else "") if args.scaling else
               f"--cameras {args.cameras} --views {args.views} --workers {args.workers} --scaling-cameras {n_scaling}"
               + (f" --seed {args.seed}" if args.seed else ""))
    lines = [f"# Fleet benchmark ({datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC)", "",
             f"`uv run python benchmarks/fleet.py {command}`; {os.cpu_count()} CPUs, load average at start "
             f"{load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f} (1 / 5 / 15 min); rendering "
             f"{time.perf_counter() - t0:.0f} s.", ""]
    ok = True
    if not (args.skip_accuracy or args.scaling):
        acc, ok = accuracy(root, work / "out", truths, args.workers, args.report)
        lines += ["## Accuracy", ""] + acc + ["", f"**{'PASS' if ok else 'FAIL'}**: every camera within 3 sigma "
                                              f"of its truth, the two defective flagged, the broken one failed, "
                                              f"nothing else flagged.", ""]
    names = [t.name for t in truths if not t.defect][:n_scaling]
    sc = scaling(root, names, work) if names else {}
    if sc:
        lines += scaling_lines(sc)
    text = "\n".join(lines) + "\n"
    print(text)
    (work / "fleet-bench.json").write_text(json.dumps(sc, indent=1))
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
