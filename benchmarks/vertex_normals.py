"""Benchmark: smooth vertex normals (area weighting unless stated) on the
standard meshes, in the caller's file order and with the vertices shuffled
(as the layout writes them, and straight by caller id for comparison),
clnormals on OpenCL (the cluster layout that a reused Topology runs on in
file order, the one-ring kernel that "auto" takes once the mesh is
renumbered by reorder_mesh, and the older fused and gather kernels)
against the numpy reference, trimesh, and VTK, Open3D and a warp-lang
scatter kernel when installed, and against the memory-bandwidth floor
measured in the same run.  Every case is timed
in interleaved rounds (benchmarks/common.interleaved_seconds).

    python benchmarks/vertex_normals.py [--sizes bunny bunny-sub2 bunny-sub3] [--rounds 11] [--out DIR]

Prints a table per mesh (median ms, vertices/s, ratios) and the per-call
overhead on a 1,024-vertex mesh, writes ``vertex_normals.json`` and
``vertex_normals.png`` (time vs size, log-log) to --out (default
benchmarks/results/).  One-time costs (topology and first call, the
second call that builds the cluster layout) are reported apart.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import pyopencl as cl
import trimesh

import clnormals
from clnormals.backends import numpy as specification
from clnormals.backends.opencl import default_queue
from clnormals.backends.opencl.device_topology import constants_of, shared_workspace
from clnormals.backends.opencl.vertex_normals import enqueue_vertex_normals

try:  # the script runs from anywhere
    from benchmarks.common import (
        STANDARD_SIZES,
        copy_bandwidth,
        floor_bytes,
        interleaved_seconds,
        machine,
        standard_mesh,
        vtk_point_normals,
    )
except ImportError:
    from common import (
        STANDARD_SIZES,
        copy_bandwidth,
        floor_bytes,
        interleaved_seconds,
        machine,
        standard_mesh,
        vtk_point_normals,
    )


def warp_scatter(vertices: np.ndarray, faces: np.ndarray):
    """The one-thread peer of issue 13: a warp-lang kernel over faces that
    atomically adds each face's cross product (area weighting) into its
    three vertices, then a normalizing kernel, on warp's CPU device
    (positions copied in and normals read out each call, as clnormals
    takes and returns numpy arrays).  None without warp-lang."""
    try:
        import warp as wp
    except ImportError:
        return None
    wp.config.quiet = True
    wp.init()

    @wp.kernel
    def scatter(p: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.int32, ndim=2), n: wp.array(dtype=wp.vec3)):
        t = wp.tid()
        a, b, c = f[t, 0], f[t, 1], f[t, 2]
        product = wp.cross(p[b] - p[a], p[c] - p[a])
        wp.atomic_add(n, a, product)
        wp.atomic_add(n, b, product)
        wp.atomic_add(n, c, product)

    @wp.kernel
    def normalize(n: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        n[i] = wp.normalize(n[i])

    positions = wp.array(vertices.astype(np.float32), dtype=wp.vec3, device="cpu")
    face_array = wp.array(faces.astype(np.int32), dtype=wp.int32, device="cpu")
    sums = wp.zeros(len(vertices), dtype=wp.vec3, device="cpu")
    host = vertices.astype(np.float32)

    def run():
        positions.assign(host)
        sums.zero_()
        wp.launch(scatter, dim=len(faces), inputs=[positions, face_array, sums], device="cpu")
        wp.launch(normalize, dim=len(vertices), inputs=[sums], device="cpu")
        wp.synchronize_device("cpu")
        return sums.numpy()

    return run


def peers(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Functions that recompute area-weighted (or, for trimesh, its own
    angle-weighted) normals from positions on every call, with the number
    of rounds each takes part in (the slow ones fewer)."""
    found = {}
    found["numpy reference (f64)"] = (lambda: specification.vertex_normals(vertices, faces, "area"), 3)

    mesh = trimesh.Trimesh(vertices, faces, process=False)

    def trimesh_normals():
        mesh._cache.clear()  # the property is cached; force the full path from positions
        return mesh.vertex_normals

    found["trimesh vertex_normals (angle)"] = (trimesh_normals, 3)
    vtk_filter = vtk_point_normals(vertices, faces)
    if vtk_filter is not None:
        found[VTK] = (vtk_filter, None)
    try:
        import open3d as o3d

        o3d_mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
        found[OPEN3D] = (lambda: o3d_mesh.compute_vertex_normals(), None)
    except ImportError:
        pass
    warp_run = warp_scatter(vertices, faces)
    if warp_run is not None:
        found[WARP] = (warp_run, None)
    return found


VTK = "vtk vtkTriangleMeshPointNormals"
OPEN3D = "open3d compute_vertex_normals (1 thread)"
WARP = "warp CPU atomic-scatter kernel (1 thread)"
BASE = "clnormals clusters, caller order"
"""The default call (method "auto"), which takes the cluster layout in the
standard meshes' file order (ring.prefers_ring: their faces join far ids)."""


def device_only(queue, topology, vertices, weighting="area", method="clusters"):
    """Kernel time with positions already on the device and normals left there."""
    device = shared_workspace(topology, queue.context)
    if method == "clusters":
        constants_of(topology, queue.context).build_clusters(queue, vertices, weighting)
    positions = cl.Buffer(queue.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=vertices)
    normals = cl.Buffer(queue.context, cl.mem_flags.WRITE_ONLY, vertices.nbytes)

    def run():
        with device.lock:
            events = enqueue_vertex_normals(queue, device, positions, normals, weighting=weighting, method=method)
            cl.wait_for_events(events)

    return run


def shuffled(vertices: np.ndarray, faces: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The same mesh with its vertices in a random order (the caller order
    with no locality at all)."""
    shuffle = np.random.default_rng(seed).permutation(len(vertices))
    return np.ascontiguousarray(vertices[shuffle]), np.argsort(shuffle).astype(np.int32)[faces]


def bench_mesh(name: str, queue, bandwidth_gbps: float, rounds: int) -> dict:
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
    one_time = result["one_time"]
    t0 = time.perf_counter()
    topo_file = clnormals.Topology(faces, n_vertices)
    clnormals.vertex_normals(vertices, topo_file, queue=queue)
    one_time["topology + first call (rows kernel)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    clnormals.vertex_normals(vertices, topo_file, queue=queue)
    one_time["second call (cluster layout built)"] = time.perf_counter() - t0
    topo_rcm = clnormals.Topology(faces, n_vertices, reorder="rcm")
    shuffled_vertices, shuffled_faces = shuffled(vertices, faces)
    topo_shuffled = clnormals.Topology(shuffled_faces, n_vertices)

    def call(positions, topology, **options):
        return lambda: clnormals.vertex_normals(positions, topology, queue=queue, **options)

    topo_straight = clnormals.Topology(shuffled_faces, n_vertices)
    renumbered = {}  # the mesh renumbered once by reorder_mesh, each method
    for method in clnormals.REORDER_METHODS:
        new_vertices, new_faces, _ = clnormals.reorder_mesh(vertices, faces, method=method)
        renumbered[method] = (np.ascontiguousarray(new_vertices), clnormals.Topology(new_faces, n_vertices))

    def straight_rows():
        """The shuffled mesh with its normals written straight by caller id
        (the layout's works_in_sequence turned off once built), to compare
        with the route the layout chose, in the same run."""
        layout = constants_of(topo_straight, queue.context).clusters()
        if layout is not None:
            layout.works_in_sequence = False
        return clnormals.vertex_normals(shuffled_vertices, topo_straight, queue=queue)

    cases = {
        BASE: (call(vertices, topo_file), None),
        "clnormals clusters, shuffled mesh": (call(shuffled_vertices, topo_shuffled), None),
        "clnormals clusters, shuffled, rows by caller id": (straight_rows, None),
        "clnormals fused, caller order": (call(vertices, topo_file, method="fused"), None),
        "clnormals fused, shuffled mesh": (call(shuffled_vertices, topo_shuffled, method="fused"), None),
        "clnormals fused, reorder='rcm'": (call(vertices, topo_rcm, method="fused"), None),
        **{
            f"clnormals clusters, reorder_mesh(method={method!r})'d": (
                call(*renumbered[method], method="clusters"),
                None,
            )
            for method in clnormals.REORDER_METHODS
        },
        "clnormals ring, caller order": (call(vertices, topo_file, method="ring"), None),
        "clnormals ring, shuffled mesh": (call(shuffled_vertices, topo_shuffled, method="ring"), None),
        **{
            f"clnormals ring, reorder_mesh(method={method!r})'d": (call(*renumbered[method], method="ring"), None)
            for method in clnormals.REORDER_METHODS
        },
        "clnormals auto, reorder_mesh(method='rcm')'d": (call(*renumbered["rcm"]), None),
        "clnormals fused, reorder_mesh(method='rcm')'d": (call(*renumbered["rcm"], method="fused"), None),
        "clnormals gather, caller order": (call(vertices, topo_file, method="gather"), None),
        "clnormals one-shot (raw faces, stream)": (call(vertices, faces), None),
        "  device only: clusters, caller order": (device_only(queue, topo_file, vertices), None),
        "  device only: fused, caller order": (device_only(queue, topo_file, vertices, method="fused"), None),
        "  device only: ring, caller order": (device_only(queue, topo_file, vertices, method="ring"), None),
        "  device only: ring, reorder_mesh(method='rcm')'d": (
            device_only(queue, renumbered["rcm"][1], renumbered["rcm"][0], method="ring"),
            None,
        ),
    }
    for weighting in ("uniform", "angle", "max"):
        cases[f"clnormals clusters, caller order, {weighting}"] = (call(vertices, topo_file, weighting=weighting), None)
    cases["clnormals fused, caller order, angle"] = (call(vertices, topo_file, weighting="angle", method="fused"), None)
    cases["clnormals ring, reorder_mesh(method='rcm')'d, angle"] = (
        call(*renumbered["rcm"], weighting="angle", method="ring"),
        None,
    )
    cases.update(peers(vertices64, faces))
    calls = {case: (fn, rounds if n is None else min(n, rounds)) for case, (fn, n) in cases.items()}
    warm_ups = {case: _twice(fn) for case, (fn, _) in calls.items()}  # a Topology's layout comes with its 2nd call
    seconds = interleaved_seconds(calls, rounds, warm_ups)
    for case, values in seconds.items():
        ms = [1e3 * x for x in values]
        row = {"case": case, "median_ms": statistics.median(ms), "min_ms": min(ms), "reps": len(ms)}
        result["rows"].append(row)
        print(f"  {case:48s} {row['median_ms']:9.2f} ms (min {row['min_ms']:8.2f}, {row['reps']} rounds)", flush=True)
    return result


def _twice(fn):
    def warm_up():
        fn()
        fn()

    return warm_up


def call_overhead(queue, rounds: int) -> dict:
    """Host-to-host time of a call on a ~1,000-vertex mesh (a 32 x 32 grid
    of vertices), and what bounds it: validation, the kernels alone, and
    the rest (buffers, mapping the result); alone and back to back."""
    n = 32
    y, x = np.mgrid[0:n, 0:n].astype(np.float32)
    vertices = np.stack([x.ravel(), y.ravel(), 0.1 * np.sin(x.ravel() + y.ravel())], axis=1).astype(np.float32)
    index = np.arange(n * n).reshape(n, n)
    quads = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], axis=-1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)
    topology = clnormals.Topology(faces, len(vertices))
    from clnormals import validate

    def call():
        return clnormals.vertex_normals(vertices, topology, queue=queue)

    def validation():
        return validate.vertices(vertices), validate.matches(topology, len(vertices))

    calls = {
        "vertex_normals(v, topology), host to host": (call, rounds),
        "  validation alone": (validation, rounds),
        "  kernels alone (device only)": (device_only(queue, topology, vertices), rounds),
    }
    seconds = interleaved_seconds(calls, rounds, {name: _twice(fn) for name, (fn, _) in calls.items()})
    result = {name: 1e3 * statistics.median(values) for name, values in seconds.items()}
    # back to back, as in a loop over frames: PoCL's worker threads stay awake
    # between calls and the code stays in cache (in the rounds above the
    # other cases run in between, and the threads fall asleep)
    for name, (fn, _) in calls.items():
        per_call = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(200):
                fn()
            per_call.append((time.perf_counter() - t0) / 200)
        result[f"{name}, 200 calls back to back, per call"] = 1e3 * statistics.median(per_call)
    return result


def table(result: dict) -> str:
    base = next(r for r in result["rows"] if r["case"] == BASE)["median_ms"]
    lines = [
        f"### {result['mesh']}: V = {result['vertices']:,}, F = {result['faces']:,}, floor {result['floor_ms']:.2f} ms",
        "",
        "| case | median ms | min ms | M vertices/s | x floor | time / clusters' |",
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
    parser.add_argument("--rounds", type=int, default=11, help="interleaved rounds (default 11)")
    args = parser.parse_args(argv)
    info = machine()
    print("\n".join(f"{k}: {v}" for k, v in info.items()))
    bandwidth = copy_bandwidth()
    print(
        f"memory bandwidth (1 GiB numpy copy, read + write): median {bandwidth['median_GBps']:.1f} GB/s, "
        f"best {bandwidth['best_GBps']:.1f}"
    )
    queue = default_queue()
    results = [bench_mesh(name, queue, bandwidth["median_GBps"], args.rounds) for name in args.sizes]
    overhead = call_overhead(queue, 4 * args.rounds)
    print()
    for result in results:
        print(table(result) + "\n")
    parts = ", ".join(f"{name.strip()} {ms:.3f}" for name, ms in overhead.items())
    print(f"per-call overhead, 1,024-vertex grid (median ms): {parts}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "vertex_normals.json").write_text(
        json.dumps({"machine": info, "bandwidth": bandwidth, "results": results, "overhead_ms": overhead}, indent=1)
    )
    plot(results, args.out / "vertex_normals.png")


if __name__ == "__main__":
    main()
