"""Benchmark: normals of regular grids (terrain, cloth) without an adjacency
list, against the generic mesh path on the same grid, the numpy reference
and the memory floor measured in the same run.

    python benchmarks/grid_normals.py [--sizes 1000 2048] [--out DIR]

For each n x n grid (a wavy, jittered sheet) and area weighting unless
named: the grid kernels with the data on the device (kernel time), the
one-call API from host numpy to host numpy (with ``out=`` and with a fresh
array), ``heightfield_normals``, the generic mesh path
(``vertex_normals`` with a ``Topology`` of ``grid_to_mesh``), and the
float64 specification.  The floor is 24 bytes per vertex (points read once,
normals written once; 16 B/vertex for heights) at the bandwidth of a numpy
copy in the same run.  Prints a table per size and writes
``grid_normals.json`` to --out (default benchmarks/results/).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import pyopencl as cl

import clnormals
from clnormals import metrics
from clnormals.backends import numpy as specification
from clnormals.backends.opencl import default_queue
from clnormals.backends.opencl.device_topology import shared_workspace
from clnormals.backends.opencl.grid_normals import enqueue_grid_normals
from clnormals.backends.opencl.vertex_normals import enqueue_vertex_normals

try:  # the script runs from anywhere
    from benchmarks.common import copy_bandwidth, interleaved_seconds, machine, time_call
except ImportError:
    from common import copy_bandwidth, interleaved_seconds, machine, time_call


def wavy_sheet(n: int, seed: int = 0) -> np.ndarray:
    """(n, n, 3) float32: z = a few sine waves plus jitter, on a unit-spaced grid."""
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64), indexing="ij")
    z = 3.0 * np.sin(j / 37.0) * np.cos(i / 53.0) + 0.5 * np.sin((i + j) / 7.0) + 0.05 * rng.standard_normal((n, n))
    return np.stack([j, i, z], axis=-1).astype(np.float32)


def device_buffer(queue, array: np.ndarray) -> cl.Buffer:
    return cl.Buffer(queue.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=array)


def grid_device_only(queue, grid, frame: np.ndarray, weighting: str):
    """Kernel time of the grid kernels: input already on the device, normals left there."""
    source = device_buffer(queue, frame)
    normals = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 12 * grid.n_vertices)

    def run():
        cl.wait_for_events(enqueue_grid_normals(queue, grid, source, normals, weighting=weighting))

    return run


def mesh_device_only(queue, topology, vertices: np.ndarray):
    """Kernel time of the generic fused mesh path on the same grid."""
    device = shared_workspace(topology, queue.context)
    positions = device_buffer(queue, vertices)
    normals = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 12 * topology.n_vertices)

    def run():
        with device.lock:
            events = enqueue_vertex_normals(queue, device, positions, normals, weighting="area", method="fused")
            cl.wait_for_events(events)

    return run


def interleaved_times(cases: dict, reps: int) -> dict:
    """Median and min ms of each case, ``reps`` calls each, timed in
    interleaved rounds (common.interleaved_seconds)."""
    seconds = interleaved_seconds({case: (fn, reps) for case, fn in cases.items()}, reps)
    return {
        case: {"median_ms": 1e3 * statistics.median(values), "min_ms": 1e3 * min(values), "reps": len(values)}
        for case, values in seconds.items()
    }


def bench_size(n: int, bandwidth: float, queue, reps: int) -> dict:
    points = wavy_sheet(n)
    heights = np.ascontiguousarray(points[..., 2])
    n_vertices = n * n
    floor_ms = 1e3 * 24 * n_vertices / bandwidth
    floor_heights_ms = 1e3 * 16 * n_vertices / bandwidth
    floors = f"floor {floor_ms:.2f} ms (24 B/V), {floor_heights_ms:.2f} ms (16 B/V, heights)"
    print(f"\n## {n} x {n} grid: {n_vertices:,} vertices; {floors}")
    t0 = time.perf_counter()
    vertices, faces = clnormals.grid_to_mesh(points)
    topology = clnormals.Topology(faces, n_vertices)
    clnormals.vertex_normals(vertices, topology, queue=queue)  # builds the slot layout, uploads it
    topology_s = time.perf_counter() - t0
    out = np.empty((n, n, 3), np.float32)
    grid = clnormals.Grid((n, n))
    terrain = clnormals.Grid((n, n), spacing=(1.0, 1.0))
    cases = {
        "grid kernel (device only)": grid_device_only(queue, grid, points, "area"),
        "grid kernel, angle (device only)": grid_device_only(queue, grid, points, "angle"),
        "heightfield kernel (device only)": grid_device_only(queue, terrain, heights, "area"),
        "generic mesh path kernel (device only)": mesh_device_only(queue, topology, vertices),
        "grid_normals, host to host, out=": lambda: clnormals.grid_normals(points, queue=queue, out=out),
        "grid_normals, host to host, new array": lambda: clnormals.grid_normals(points, queue=queue),
        "heightfield_normals, host to host, out=": lambda: clnormals.heightfield_normals(heights, queue=queue, out=out),
        "vertex_normals(grid_to_mesh), Topology reused": lambda: clnormals.vertex_normals(
            vertices, topology, queue=queue
        ),
        "numpy reference (float64)": lambda: specification.grid_normals(points, grid, "area"),
    }
    result = {"n": n, "vertices": n_vertices, "floor_ms": floor_ms, "topology_build_s": topology_s, "rows": []}
    slow = {case: cases.pop(case) for case in [c for c in cases if c.startswith("numpy")]}
    for case, timing in interleaved_times(cases, reps).items():
        result["rows"].append({"case": case, **timing})
    for case, fn in slow.items():
        result["rows"].append({"case": case, **time_call(fn, min_reps=2, max_reps=3, budget_s=1.0)})
    median = {row["case"]: row["median_ms"] for row in result["rows"]}
    grid_kernel = median["grid kernel (device only)"]
    print("\n| case | median ms | min ms | x floor | generic mesh kernel / this |")
    print("|---|---|---|---|---|")
    for row in result["rows"]:
        mesh_ratio = median["generic mesh path kernel (device only)"] / row["median_ms"]
        floor = floor_heights_ms if row["case"].startswith("heightfield") else floor_ms
        print(
            f"| {row['case']} | {row['median_ms']:.2f} | {row['min_ms']:.2f} | {row['median_ms'] / floor:.1f} | "
            f"{mesh_ratio:.2f} |"
        )
    print(f"| floor, 24 B/vertex | {floor_ms:.2f} | | 1.0 | |")
    result["grid_kernel_over_floor"] = grid_kernel / floor_ms
    result["mesh_kernel_over_grid_kernel"] = median["generic mesh path kernel (device only)"] / grid_kernel
    result["mesh_api_over_grid_api"] = (
        median["vertex_normals(grid_to_mesh), Topology reused"] / median["grid_normals, host to host, out="]
    )
    print(
        f"\ngrid kernel: {result['grid_kernel_over_floor']:.2f}x the floor; the generic mesh kernel takes "
        f"{result['mesh_kernel_over_grid_kernel']:.2f}x as long (host to host: "
        f"{result['mesh_api_over_grid_api']:.2f}x); the mesh path's Topology took {topology_s:.1f} s to build"
    )
    return result


def accuracy(n: int = 500) -> list[dict]:
    """Worst and p99 angle (degrees) of grid_normals and heightfield_normals
    against the float64 reference at vertices with kappa <= 100, per
    weighting and wrap, on an n x n jittered sheet with some quads collapsed."""
    points = wavy_sheet(n, seed=1)
    rng = np.random.default_rng(2)
    for a, b in rng.integers(0, n - 1, size=(n * n // 50, 2)):
        points[a : a + 2, b : b + 2] = points[a, b]
    heights = np.ascontiguousarray(points[..., 2])
    rows = []
    print(f"\n## accuracy: {n} x {n} sheet, some quads collapsed; degrees at vertices with kappa <= 100")
    print("| input | weighting | wrap | max | p99 | well-conditioned | NaN |\n|---|---|---|---|---|---|---|")
    for weighting in clnormals.WEIGHTINGS:
        for wrap in [(False, False), (True, True)]:
            for kind in ("points", "heights"):
                if kind == "points":
                    normals = clnormals.grid_normals(points, weighting=weighting, wrap=wrap)
                    vertices, faces = clnormals.grid_to_mesh(points, wrap=wrap)
                    vertices = vertices.astype(np.float64)
                    grid = clnormals.Grid(points.shape[:2], wrap=wrap)
                    expected = specification.grid_normals(points, grid, weighting)
                else:
                    if wrap != (False, False):
                        continue  # periodic: the reference pads; kappa below needs the plain mesh
                    normals = clnormals.heightfield_normals(heights, weighting=weighting)
                    vertices = clnormals.grid.heightfield_points(heights.astype(np.float64), (1.0, 1.0)).reshape(-1, 3)
                    faces = clnormals.Grid((n, n)).faces()
                    grid = clnormals.Grid(heights.shape, spacing=(1.0, 1.0))
                    expected = specification.grid_normals(heights, grid, weighting)
                good = metrics.condition_numbers(vertices, faces, weighting) <= 100
                error = metrics.angles_deg(normals.reshape(-1, 3)[good], expected.reshape(-1, 3)[good])
                row = {
                    "input": kind,
                    "weighting": weighting,
                    "wrap": wrap,
                    "max_deg": float(error.max()),
                    "p99_deg": float(np.percentile(error, 99)),
                    "well_conditioned": float(good.mean()),
                    "nan": int(np.isnan(normals).sum()),
                }
                rows.append(row)
                print(
                    f"| {kind} | {weighting} | {wrap} | {row['max_deg']:.2e} | {row['p99_deg']:.2e} | "
                    f"{row['well_conditioned']:.4f} | {row['nan']} |"
                )
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", type=int, default=[1000, 2048])
    parser.add_argument("--reps", type=int, default=30)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    info = machine()
    print("\n".join(f"{k}: {v}" for k, v in info.items()))
    bandwidth = copy_bandwidth()
    print(f"memory bandwidth (numpy copy): median {bandwidth['median_GBps']:.1f} GB/s")
    queue = default_queue()
    results = [bench_size(n, bandwidth["median_GBps"] * 1e9, queue, args.reps) for n in args.sizes]
    agreement = accuracy()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "grid_normals.json").write_text(
        json.dumps({"machine": info, "bandwidth": bandwidth, "results": results, "accuracy": agreement}, indent=1)
    )


if __name__ == "__main__":
    main()
