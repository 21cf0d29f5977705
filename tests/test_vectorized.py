"""The kernels whose speed rests on PoCL vectorizing them across work-items
still get vectorized.

PoCL 3.0 (LLVM 14, PyPI's) widens a kernel's loop over work-items only when
the kernel body suits LLVM's loop vectorizer, and neutral-looking edits have
stopped it: ring_build without its closed-fan test ran 112-125 ms at 2.22M
vertices against 44-46, and the float4 rows of a Topology(reorder="rcm"),
loaded as one vector, left vertex_normals_fused and vertex_normals_ring
unvectorized (38-40 ms against 26-30; docs/performance.md, "Fifteenth
session").  The bits do not change, so no other test sees it; the
compiler's remarks do.  This runs the library in a child process with
PoCL's and clnormals' program caches off and POCL_VECTORIZER_REMARKS=1, and reads, for each
kernel built, the loop vectorizer's remark on its work-group function.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections import defaultdict

import pytest

from clnormals.backends.opencl import context, ring

VECTORIZED = (
    "vertex_normals_fused",
    "vertex_normals_ring",
    "ring_build",
    "corner_normals_fused",
    "stream_finish",
    "grid_normals_interior",
    "grid_normals_edges",
    "grid_normals_heightfield_interior",
    "grid_normals_heightfield_edges",
)
"""Kernels written to be vectorized across work-items (each says so in its
comment), in every variant the workload below builds: each weighting, and
packed and float4 positions.  (topology_build.cl's link_slots is written
so too, but LLVM 14's cost model declines it: "the cost-model indicates
that vectorization is not beneficial".)"""

WORKLOAD = """
import numpy as np, trimesh, clnormals
mesh = trimesh.creation.icosphere(subdivisions=5)
vertices = mesh.vertices.astype(np.float32)
for reorder in (None, "rcm"):  # packed positions, then the float4 internal copy
    topology = clnormals.Topology(mesh.faces, len(vertices), reorder=reorder)
    for weighting in clnormals.WEIGHTINGS:
        for method in ("fused", "ring", "stream"):
            clnormals.vertex_normals(vertices, topology, weighting=weighting, method=method)
        for rule in clnormals.RULES:
            clnormals.corner_normals(vertices, topology, crease_angle=30.0, weighting=weighting, rule=rule)
heights = np.random.default_rng(0).random((40, 30)).astype(np.float32)
clnormals.heightfield_normals(heights)
columns, rows = np.meshgrid(np.arange(30.0), np.arange(40.0))
clnormals.grid_normals(np.dstack([columns, rows, heights]).astype(np.float32))
"""

_WORK_GROUP = re.compile(r"'_pocl_kernel_(\w+?)' inlined into '_pocl_kernel_\1_workgroup'")
_LOOP_REMARK = re.compile(
    r"vectorized loop \(vectorization width: (\d+)"
    r"|loop not vectorized[^<\n]*|the cost-model indicates that vectorization is not beneficial"
)


def loop_remarks(log: str) -> dict[str, list[str]]:
    """For each kernel in PoCL's remark log, the loop vectorizer's first
    remark after each of its work-group functions was made: the width as a
    string ("8"), or the "loop not vectorized" text."""
    found: dict[str, list[str]] = defaultdict(list)
    starts = list(_WORK_GROUP.finditer(log))
    ends = [start.start() for start in starts[1:]] + [len(log)]
    for start, end in zip(starts, ends, strict=True):
        remark = _LOOP_REMARK.search(log, start.end(), end)
        found[start.group(1)].append("none" if remark is None else remark.group(1) or remark.group(0))
    return found


def test_loop_remarks_parses_pocl_log():
    log = (
        "<unknown>:0:0: '_pocl_kernel_a' inlined into '_pocl_kernel_a_workgroup' with (cost=always)"
        "<unknown>:0:0: vectorized loop (vectorization width: 8, interleaved count: 1)"
        "<unknown>:0:0: '_pocl_kernel_b' inlined into '_pocl_kernel_b_workgroup' with (cost=always)"
        "<unknown>:0:0: loop not vectorized: instruction return type cannot be vectorized"
        "<unknown>:0:0: vectorized loop (vectorization width: 4, interleaved count: 1)"
        "<unknown>:0:0: '_pocl_kernel_a' inlined into '_pocl_kernel_a_workgroup' with (cost=always)"
        "<unknown>:0:0: '_pocl_kernel_c' inlined into '_pocl_kernel_c_workgroup' with (cost=always)"
        "<unknown>:0:0: the cost-model indicates that vectorization is not beneficial"
    )
    assert loop_remarks(log) == {
        "a": ["8", "none"],
        "b": ["loop not vectorized: instruction return type cannot be vectorized"],
        "c": ["the cost-model indicates that vectorization is not beneficial"],
    }


@pytest.mark.slow
def test_kernels_written_to_vectorize_are_vectorized(queue):
    if not (ring.measured_fast_on(queue.device) and context.pocl_llvm_major(queue.device.platform) == 14):
        pytest.skip(f"the remarks checked are PoCL 3.0's (LLVM 14), not {queue.device.platform.version.strip()}'s")
    # neither PoCL's cache nor clnormals' own (a binary holds the work-group
    # functions already made, and PoCL then makes and remarks on none)
    environment = {**os.environ, "POCL_KERNEL_CACHE": "0", "CLNORMALS_CACHE_DIR": "", "POCL_VECTORIZER_REMARKS": "1"}
    result = subprocess.run(
        [sys.executable, "-c", WORKLOAD], capture_output=True, text=True, env=environment, timeout=600, check=False
    )
    assert result.returncode == 0, result.stderr[-4000:]
    remarks = loop_remarks(result.stdout)  # PoCL writes its remarks to stdout
    assert remarks, "PoCL wrote no work-group remarks: POCL_VECTORIZER_REMARKS had no effect"
    for name in VECTORIZED:
        assert name in remarks, f"the workload built no {name}"
        widths = remarks[name]
        assert all(width.isdigit() and int(width) >= 4 for width in widths), f"{name}: {widths}"
