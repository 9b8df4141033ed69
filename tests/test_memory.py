"""memory.keep_freed_memory: freed large blocks are reused instead of page-faulted in again (glibc).

The reference is the kernel's own count of minor page faults (getrusage), in a fresh
interpreter, so the default allocator is measured first. The tensor is 40 MB: above glibc's
largest dynamic mmap threshold (32 MB), so by default it is mmapped and unmapped every time (a
training step's mix of 0.5-15 MB tensors defeats the dynamic threshold too: ~5 300 faults per
step, measured). After the setting a few allocations go by before freed blocks are reused
(measured: 4-5), so each count follows untimed ones.
"""
import json
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, resource, torch
from lugre_torch.cli.memory import keep_freed_memory

def faults_per_allocation(n=5 * 10 ** 6, repeats=5, untimed=10):  # 40 MB of float64
    for _ in range(untimed):
        torch.ones(n, dtype=torch.float64)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(repeats):
        torch.ones(n, dtype=torch.float64)
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / repeats

default = faults_per_allocation()
took = keep_freed_memory()
print(json.dumps({"default": default, "took": took, "kept": faults_per_allocation()}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keep_freed_memory_stops_page_faults_of_large_tensors():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["took"]
    pages = 40e6 / 4096
    assert result["default"] > 0.5 * pages  # every page of every allocation faulted in
    assert result["kept"] < 0.01 * pages
