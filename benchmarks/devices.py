"""Benchmark: the vertex-normal paths on every OpenCL device this machine
has, in one run: for instance PyPI's PoCL next to a distribution's newer
one (Debian: ``apt-get install pocl-opencl-icd``; pyopencl's PyPI wheel
lists both platforms).

    python benchmarks/devices.py [--sizes bunny bunny-sub3] [--rounds 11]

For each standard mesh and device: the cluster layout (a reused Topology's
steady state), the fused kernel, the rows kernel (a Topology's first call)
and the one-shot stream kernel, median ms host to host, every case of every
device interleaved in rounds (benchmarks/common.interleaved_seconds), and
VTK's filter as the common yardstick when installed.
"""

from __future__ import annotations

import argparse
import re
import statistics

import numpy as np
import pyopencl as cl

import clnormals
from clnormals.backends.opencl import vertex_normals as opencl_vertex_normals
from clnormals.backends.opencl.context import all_devices

try:  # the script runs from anywhere
    from benchmarks.common import STANDARD_SIZES, copy_bandwidth, interleaved_seconds, standard_mesh, vtk_point_normals
except ImportError:
    from common import STANDARD_SIZES, copy_bandwidth, interleaved_seconds, standard_mesh, vtk_point_normals


def device_label(device: cl.Device) -> str:
    """A short name: "PoCL 3.1+debian, LLVM 15.0.6" from the platform's
    version string, else the platform's name."""
    version = device.platform.version
    found = [re.search(pattern, version) for pattern in (r"PoCL \S+", r"LLVM \S+")]
    names = [match.group(0).rstrip(",") for match in found if match]
    return ", ".join(names) or device.platform.name.strip()


def cases_for(device: cl.Device, vertices: np.ndarray, faces: np.ndarray) -> dict:
    queue = cl.CommandQueue(cl.Context([device]))
    topology = clnormals.Topology(faces, len(vertices))
    label = device_label(device)

    def method(name):
        return lambda: opencl_vertex_normals.vertex_normals(vertices, topology, "area", method=name, queue=queue)

    return {
        f"{label}: clusters": method("clusters"),
        f"{label}: fused": method("fused"),
        f"{label}: rows (a Topology's first call)": method("rows"),
        f"{label}: one-shot stream": lambda: clnormals.vertex_normals(vertices, faces, queue=queue),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["bunny", "bunny-sub3"], choices=list(STANDARD_SIZES))
    parser.add_argument("--rounds", type=int, default=11)
    args = parser.parse_args(argv)
    devices = all_devices()
    print("devices: " + "; ".join(f"{d.name.strip()} ({device_label(d)})" for d in devices))
    bandwidth = copy_bandwidth()["median_GBps"]
    print(f"copy bandwidth {bandwidth:.1f} GB/s")
    for name in args.sizes:
        label, vertices64, faces = standard_mesh(name)
        vertices = vertices64.astype(np.float32)
        cases = {}
        for device in devices:
            cases.update(cases_for(device, vertices, faces))
        vtk_filter = vtk_point_normals(vertices, faces)
        if vtk_filter is not None:
            cases["vtk vtkTriangleMeshPointNormals"] = vtk_filter
        calls = {case: (fn, args.rounds) for case, fn in cases.items()}

        def twice(fn):
            return lambda: (fn(), fn())

        seconds = interleaved_seconds(calls, args.rounds, {case: twice(fn) for case, fn in cases.items()})
        print(f"\n### {label}: V = {len(vertices):,} (median ms of {args.rounds} interleaved rounds)\n")
        print("| case | median ms | min ms |\n|---|---|---|")
        for case, values in seconds.items():
            print(f"| {case} | {1e3 * statistics.median(values):.2f} | {1e3 * min(values):.2f} |")


if __name__ == "__main__":
    main()
