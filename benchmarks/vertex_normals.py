"""Benchmark: smooth vertex normals (area weighting unless stated) on the
standard meshes, clnormals on OpenCL against the numpy reference, trimesh,
and VTK / Open3D when installed, and against the memory-bandwidth floor
measured in the same run.

    python benchmarks/vertex_normals.py [--sizes bunny bunny-sub2 bunny-sub3] [--out DIR]

Prints a table per mesh (median ms, vertices/s, ratios), writes
``vertex_normals.json`` and ``vertex_normals.png`` (time vs size, log-log)
to --out (default benchmarks/results/).  One-time costs (topology build,
first call = program build + upload) are reported apart.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pyopencl as cl
import trimesh

import clnormals
from clnormals.backends import numpy as specification
from clnormals.backends.opencl import default_queue
from clnormals.backends.opencl.device_topology import shared_workspace
from clnormals.backends.opencl.vertex_normals import enqueue_vertex_normals

try:  # the script runs from anywhere
    from benchmarks.common import (
        STANDARD_SIZES,
        copy_bandwidth,
        floor_bytes,
        machine,
        standard_mesh,
        time_call,
        vtk_polydata,
    )
except ImportError:
    from common import STANDARD_SIZES, copy_bandwidth, floor_bytes, machine, standard_mesh, time_call, vtk_polydata


def peers(vertices: np.ndarray, faces: np.ndarray, slow_budget: float) -> dict:
    """Functions that recompute area-weighted (or, for trimesh, its own
    angle-weighted) normals from positions on every call."""
    found = {}
    found["numpy reference (f64)"] = lambda: specification.vertex_normals(vertices, faces, "area")

    mesh = trimesh.Trimesh(vertices, faces, process=False)

    def trimesh_normals():
        mesh._cache.clear()  # the property is cached; force the full path from positions
        return mesh.vertex_normals

    found["trimesh vertex_normals (angle)"] = trimesh_normals
    try:
        import vtk

        poly = vtk_polydata(vertices, faces)
        normals_filter = vtk.vtkTriangleMeshPointNormals()
        normals_filter.SetInputData(poly)

        def vtk_normals():
            poly.Modified()
            normals_filter.Update()
            return normals_filter.GetOutput().GetPointData().GetNormals()

        found["vtk vtkTriangleMeshPointNormals"] = vtk_normals
    except ImportError:
        pass
    try:
        import open3d as o3d

        o3d_mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
        found["open3d compute_vertex_normals"] = lambda: o3d_mesh.compute_vertex_normals()
    except ImportError:
        pass
    return found


def device_only(queue, topology, vertices, weighting="area", method="fused"):
    """Kernel time with positions already on the device and normals left there."""
    device = shared_workspace(topology, queue.context)
    positions = cl.Buffer(queue.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=vertices)
    normals = cl.Buffer(queue.context, cl.mem_flags.WRITE_ONLY, vertices.nbytes)

    def run():
        with device.lock:
            events = enqueue_vertex_normals(queue, device, positions, normals, weighting=weighting, method=method)
            cl.wait_for_events(events)

    return run


def bench_mesh(name: str, queue, bandwidth_gbps: float) -> dict:
    label, vertices64, faces = standard_mesh(name)
    vertices = vertices64.astype(np.float32)
    n_vertices, n_faces = len(vertices), len(faces)
    floor_ms = 1e3 * floor_bytes(n_vertices, n_faces) / (bandwidth_gbps * 1e9)
    result = {"mesh": label, "vertices": n_vertices, "faces": n_faces, "floor_ms": floor_ms, "one_time": {}, "rows": []}
    print(
        f"\n## {label}: V = {n_vertices:,}, F = {n_faces:,}; floor {floor_ms:.2f} ms "
        f"({floor_bytes(n_vertices, n_faces) / 1e6:.1f} MB at {bandwidth_gbps:.1f} GB/s)",
        flush=True,
    )

    t0 = time.perf_counter()
    topo_file = clnormals.Topology(faces, n_vertices)
    topo_file.slots  # noqa: B018 -- build the fused layout now, to time it
    result["one_time"]["topology (caller order)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    topo_rcm = clnormals.Topology(faces, n_vertices, reorder="rcm")
    topo_rcm.slots  # noqa: B018
    result["one_time"]["topology (reorder='rcm')"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    adopted_vertices, adopted_faces, _ = clnormals.reorder_mesh(vertices, faces)
    topo_adopted = clnormals.Topology(adopted_faces, n_vertices)
    topo_adopted.slots  # noqa: B018
    result["one_time"]["reorder_mesh + topology"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    clnormals.vertex_normals(vertices, topo_file, queue=queue)
    result["one_time"]["first call (program build + upload)"] = time.perf_counter() - t0
    # the same mesh with its vertices in random order: where internal reordering pays
    shuffle = np.random.default_rng(0).permutation(n_vertices)
    shuffled_vertices = np.ascontiguousarray(vertices[shuffle])
    shuffled_faces = np.argsort(shuffle).astype(np.int32)[faces]
    topo_shuffled = clnormals.Topology(shuffled_faces, n_vertices)
    topo_shuffled_rcm = clnormals.Topology(shuffled_faces, n_vertices, reorder="rcm")

    cases = {
        "clnormals fused, caller order": lambda: clnormals.vertex_normals(vertices, topo_file, queue=queue),
        "clnormals fused, reorder='rcm'": lambda: clnormals.vertex_normals(vertices, topo_rcm, queue=queue),
        "clnormals fused, reorder_mesh'd mesh": lambda: clnormals.vertex_normals(
            adopted_vertices, topo_adopted, queue=queue
        ),
        "clnormals gather, caller order": lambda: clnormals.vertex_normals(
            vertices, topo_file, queue=queue, method="gather"
        ),
        "clnormals fused, shuffled mesh": lambda: clnormals.vertex_normals(
            shuffled_vertices, topo_shuffled, queue=queue
        ),
        "clnormals fused, shuffled mesh, reorder='rcm'": lambda: clnormals.vertex_normals(
            shuffled_vertices, topo_shuffled_rcm, queue=queue
        ),
        "  device only: fused, caller order": device_only(queue, topo_file, vertices),
        "  device only: fused, reorder_mesh'd": device_only(queue, topo_adopted, adopted_vertices),
    }
    for weighting in ("uniform", "angle", "max"):
        cases[f"clnormals fused, caller order, {weighting}"] = lambda w=weighting: clnormals.vertex_normals(
            vertices, topo_file, weighting=w, queue=queue
        )
    slow_budget = 3.0
    for peer, fn in peers(vertices64, faces, slow_budget).items():
        cases[peer] = fn

    for case, fn in cases.items():
        slow = not case.startswith(("clnormals", "  device"))
        timing = time_call(fn, min_reps=3 if slow else 7, budget_s=slow_budget if slow else 2.0)
        result["rows"].append({"case": case, **timing})
        print(
            f"  {case:44s} {timing['median_ms']:9.2f} ms (min {timing['min_ms']:8.2f}, {timing['reps']} reps)",
            flush=True,
        )
    return result


def table(result: dict) -> str:
    base = next(r for r in result["rows"] if r["case"] == "clnormals fused, caller order")["median_ms"]
    lines = [
        f"### {result['mesh']}: V = {result['vertices']:,}, F = {result['faces']:,}, floor {result['floor_ms']:.2f} ms",
        "",
        "| case | median ms | min ms | M vertices/s | x floor | vs clnormals fused |",
        "|---|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        m = row["median_ms"]
        lines.append(
            f"| {row['case'].strip()} | {m:.2f} | {row['min_ms']:.2f} | {result['vertices'] / m / 1e3:.1f} | "
            f"{m / result['floor_ms']:.1f} | {m / base:.2f} |"
        )
    lines += ["", "one-time: " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in result["one_time"].items())]
    return "\n".join(lines)


def plot(results: list[dict], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed (pip install clnormals[bench]): no plot")
        return
    figure, axes = plt.subplots(figsize=(8, 5.5))
    sizes = [r["vertices"] for r in results]
    cases = [row["case"] for row in results[0]["rows"]]
    colors = plt.cm.tab20(np.linspace(0, 1, len(cases)))
    for case, color in zip(cases, colors, strict=True):
        times = [next(row["median_ms"] for row in r["rows"] if row["case"] == case) for r in results]
        style = ":" if "device only" in case else "-" if case.startswith("clnormals") else "--"
        axes.plot(sizes, times, style, marker="o", color=color, label=case.strip())
    axes.plot(sizes, [r["floor_ms"] for r in results], "k--", label="memory floor (48 B/vertex)")
    axes.set(
        xscale="log",
        yscale="log",
        xlabel="vertices",
        ylabel="median ms per call",
        title="vertex normals (area weighting unless named)",
    )
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--sizes", nargs="+", default=["bunny", "bunny-sub2", "bunny-sub3"], choices=list(STANDARD_SIZES)
    )
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    info = machine()
    print("\n".join(f"{k}: {v}" for k, v in info.items()))
    bandwidth = copy_bandwidth()
    print(
        f"memory bandwidth (1 GiB numpy copy, read + write): median {bandwidth['median_GBps']:.1f} GB/s, "
        f"best {bandwidth['best_GBps']:.1f}"
    )
    queue = default_queue()
    results = [bench_mesh(name, queue, bandwidth["median_GBps"]) for name in args.sizes]
    print()
    for result in results:
        print(table(result) + "\n")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "vertex_normals.json").write_text(
        json.dumps({"machine": info, "bandwidth": bandwidth, "results": results}, indent=1)
    )
    plot(results, args.out / "vertex_normals.png")


if __name__ == "__main__":
    main()
