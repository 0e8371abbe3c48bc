"""The kernels compile once per machine (calib.refine.warm): later processes load them from the cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from calib.refine.warm import _warm_up_view, kernel_cache_marker

_ENSURE = "from calib.refine.warm import ensure_kernels_compiled; print(ensure_kernels_compiled())"
_LOAD = """
import json, sys
import numpy as np
from numba.core.registry import CPUDispatcher
import calib.refine.warm as warm
warm.warm_kernels()
hits = misses = 0
for name, module in list(sys.modules.items()):
    if name.startswith("calib.refine.") and name.endswith("_kernel"):
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher) and value.signatures:
                hits += sum(value.stats.cache_hits.values())
                misses += sum(value.stats.cache_misses.values())
print(json.dumps({"hits": hits, "misses": misses}))
"""


def _run(code: str, cache_dir) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_the_warm_up_board_is_refined_to_its_true_corners():
    from calib.refine import refine_corners

    view = _warm_up_view()
    result = refine_corners(view.image, view.corners + np.array([0.3, -0.2]), pattern_size=(4, 3))
    assert list(result.status) == ["ok"] * 12
    np.testing.assert_allclose(result.corners, view.corners, atol=1e-5, rtol=0)  # noise-free and symmetric: 1.1e-7 px measured


def test_kernels_compile_once_then_every_process_loads_them_from_the_cache(tmp_path):
    cache = tmp_path / "numba-cache"
    assert _run(_ENSURE, cache) == "True"  # cold cache: compiled here
    assert any(cache.rglob("*.nbi")), "numba wrote no cache index"
    assert _run(_ENSURE, cache) == "False"  # the marker says done: nothing to do
    counts = json.loads(_run(_LOAD, cache))
    assert counts["misses"] == 0 and counts["hits"] >= 5  # a new process compiles nothing


def test_the_marker_follows_the_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "a"))
    a = kernel_cache_marker()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "b"))
    b = kernel_cache_marker()
    assert a.parent == tmp_path / "a" and b.parent == tmp_path / "b" and a.name != b.name


def test_a_missing_marker_deletes_calib_s_cached_kernels_and_only_them(tmp_path, monkeypatch):
    """numba re-checks only a kernel's own file: a changed callee (quickselect.py) must not leave stale code."""
    from calib.refine.warm import _purge_kernel_caches

    cache = tmp_path / "cache" / "calib" / "refine"
    cache.mkdir(parents=True)
    ours = [cache / "edge_kernel.edge_windows-40.py312.nbi", cache / "quickselect.kth_smallest-16.py312.1.nbc",
            cache / "_gray_kernel._gray8-19.py312.nbi"]
    other = [cache / "edge_kernel.cpython-312.pyc", tmp_path / "cache" / "scipy_thing.f-1.py312.nbi"]
    for path in ours + other:
        path.write_bytes(b"x")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    assert _purge_kernel_caches() == 3
    assert not any(p.exists() for p in ours) and all(p.exists() for p in other)


def test_the_marker_changes_with_a_compiled_helper_s_source(monkeypatch):
    import calib.refine.warm as warm

    before = kernel_cache_marker().name
    sources = warm._kernel_sources()
    assert any(p.name == "quickselect.py" for p in sources)
    real = type(sources[0]).read_bytes
    monkeypatch.setattr(type(sources[0]), "read_bytes",
                        lambda self: real(self) + (b"# edited" if self.name == "quickselect.py" else b""))
    assert kernel_cache_marker().name != before


def test_the_marker_changes_with_the_erf_table(monkeypatch):
    """The junction kernel holds the erf table as a compiled constant: a changed table must recompile it."""
    import calib.refine.junction as junction

    before = kernel_cache_marker().name
    table = junction.erf_table().copy()
    table[40, 3] = np.nextafter(table[40, 3], 1.0)
    monkeypatch.setattr(junction, "erf_table", lambda: table)
    assert kernel_cache_marker().name != before
