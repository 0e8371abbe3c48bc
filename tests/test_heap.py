"""glibc's heap thresholds (calib.refine.heap): set once per process, unless the environment sets them."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_CHECK = """
import resource
import numpy as np
from calib.refine import heap
print(heap.keep_heap(), heap.keep_heap())
a = np.ones(1 << 18); del a  # 2 MB, freed
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
a = np.ones(1 << 18)  # the same 2 MB again
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _run(env_extra=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env.update(env_extra or {})
    out = subprocess.run([sys.executable, "-c", _CHECK], capture_output=True, text=True, env=env, check=True)
    first, faults = out.stdout.split("\n")[:2]
    return first, int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_arrays_are_reused_without_page_faults():
    first, faults = _run()
    assert first == "True True"
    assert faults < 50  # the 512 pages of 4 kB are faulted in again with glibc's defaults


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_environment_keeps_its_own_settings():
    first, faults = _run({"MALLOC_TRIM_THRESHOLD_": "131072"})
    assert first == "False False"
    assert faults > 400  # glibc's own behaviour: the 2 MB are mapped again
