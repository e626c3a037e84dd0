"""The allocator settings: a freed array's pages are reused, not faulted in again."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipeline import allocator
from pipeline.executor import LOCAL_WORKER_CONFIG

# minor page faults of 10 rounds of 8 arrays of 1 MB held at once, then freed, as a
# stage's intermediate arrays are (a fresh process each)
FAULTS = """
import resource, sys
import numpy as np
from pipeline.allocator import tune_allocator
if sys.argv[1] == "tuned":
    assert tune_allocator() and tune_allocator()

def round_():
    held = [np.ones(2**17) for _ in range(8)]
    del held

round_()  # the first round grows the heap
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    round_()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    out = subprocess.run(
        [sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, check=True
    )
    return int(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_tuned_process_reuses_freed_pages():
    pages = 8 * 2**20 // 4096  # 2,048 per round
    assert _faults("default") >= 5 * pages  # the heap trimmed and faulted in anew
    assert _faults("tuned") < pages // 4  # the heap keeps them


def test_workers_get_the_same_settings_from_their_environment():
    for name, value in allocator.ENVIRON.items():
        assert LOCAL_WORKER_CONFIG[f"distributed.nanny.pre-spawn-environ.{name}"] == value
