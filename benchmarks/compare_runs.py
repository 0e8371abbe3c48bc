"""Compare the numbers of two run folders: every JSON file below them, number by number.

    uv run python benchmarks/compare_runs.py BEFORE_DIR AFTER_DIR

Prints, per JSON file (run.json, report.json, compare/*.json, truth.json),
how many numbers differ by more than 1e-9 and the largest difference;
timestamps, timings and paths are skipped.  Used to show that a refactor
left every result the same (e.g. two `calib run` or `calib demo` folders of
the same images made by two commits).
"""
import json, math, sys
from pathlib import Path

SKIP = {"created", "timings_s", "seconds", "calib_version", "config", "image_folder", "folder", "for_run",
        "timings", "holdout_cpu_s", "ms_per_image", "wall_s", "cpu_s", "source"}

def walk(a, b, path, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in set(a) | set(b):
            if k in SKIP or "seconds" in k or k.endswith("_s"):
                continue
            if k not in a or k not in b:
                out.append((path + "." + k, "missing on one side", None)); continue
            walk(a[k], b[k], path + "." + k, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((path, f"length {len(a)} vs {len(b)}", None)); return
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", out)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        d = abs(a - b)
        if not (d <= 1e-9 or (math.isnan(a) and math.isnan(b))):
            out.append((path, d, (a, b)))
    elif a != b:
        out.append((path, "differs", (str(a)[:80], str(b)[:80])))

def main(x, y):
    x, y = Path(x), Path(y)
    worst = 0.0
    for f in sorted(p.relative_to(x) for p in x.rglob("*.json")):
        if not (y / f).exists():
            print(f"{f}: only in {x}"); continue
        out = []
        walk(json.loads((x / f).read_text()), json.loads((y / f).read_text()), "", out)
        num = [d for _, d, _ in out if isinstance(d, float)]
        other = [(p, d, v) for p, d, v in out if not isinstance(d, float)]
        m = max(num, default=0.0)
        worst = max(worst, m)
        print(f"{f}: {len(num)} numbers differ by > 1e-9, largest {m:.3g}; {len(other)} other differences")
        for p, d, v in sorted(out, key=lambda t: -(t[1] if isinstance(t[1], float) else 0))[:6]:
            print(f"    {p}: {d} {v}")
    print(f"largest numeric difference: {worst:.3g}")

main(*sys.argv[1:3])
