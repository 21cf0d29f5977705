"""Benchmark: crease-aware corner normals (30 degrees, area weighting unless
named) on the standard meshes: clnormals on OpenCL, cone and fan rules,
against the numpy reference, libigl's per_corner_normals (cone) and VTK's
vtkPolyDataNormals splitting (fan) when installed, and against the memory
floor measured in the same run; plus welding and soup normals throughput.

    python benchmarks/corner_normals.py [--sizes bunny bunny-sub2 bunny-sub3] [--rounds 9] [--out DIR]

Every case is timed in interleaved rounds (benchmarks/common.interleaved_seconds),
the vertex normals of the same Topology among them for the ratio.

Prints a table per mesh (median ms, ratios) and writes
``corner_normals.json`` to --out (default benchmarks/results/).  The numpy
reference runs up to --reference-max vertices (default 600k; it takes
~25 s per call at 2.2M).  Also reports, per mesh, how far each peer is from
the reference of its own rule and weighting.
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

try:  # the script runs from anywhere
    from benchmarks.common import (
        STANDARD_SIZES,
        copy_bandwidth,
        interleaved_seconds,
        machine,
        standard_mesh,
        vtk_polydata,
    )
except ImportError:
    from common import STANDARD_SIZES, copy_bandwidth, interleaved_seconds, machine, standard_mesh, vtk_polydata

import importlib

corner_stage = importlib.import_module("clnormals.backends.opencl.corner_normals")

CREASE = 30.0


def corner_floor_bytes(n_vertices: int, n_faces: int) -> int:
    """Fewest bytes one recomputation moves: positions read (12 B/V), faces
    read (12 B/F), one normal per corner written (36 B/F)."""
    return 12 * n_vertices + 48 * n_faces


def device_only(queue, topology, vertices, rule):
    """Kernel time: positions already on the device, normals left there."""
    device = shared_workspace(topology, queue.context)
    positions = cl.Buffer(queue.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=vertices)
    normals = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 36 * topology.n_faces)

    def run():
        with device.lock:
            events = corner_stage.enqueue_corner_normals(
                queue, device, positions, normals, crease_angle=CREASE, weighting="area", rule=rule
            )
            cl.wait_for_events(events)

    return run


def libigl_case(vertices64, faces):
    try:
        import igl
    except ImportError:
        return None
    faces64 = faces.astype(np.int64)
    return lambda: igl.per_corner_normals(vertices64, faces64, CREASE)


def vtk_case(vertices, faces):
    """vtkPolyDataNormals with splitting at the feature angle (a fan split,
    uniform weights), returning per-corner normals."""
    try:
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:
        return None
    poly = vtk_polydata(vertices, faces)
    split = vtk.vtkPolyDataNormals()
    split.SetInputData(poly)
    split.SetFeatureAngle(CREASE)
    split.SplittingOn()
    split.ConsistencyOff()
    split.AutoOrientNormalsOff()
    split.ComputeCellNormalsOff()

    def run():
        poly.Modified()
        split.Update()
        output = split.GetOutput()
        normals = vtk_to_numpy(output.GetPointData().GetNormals())
        corner_points = vtk_to_numpy(output.GetPolys().GetConnectivityArray()).reshape(-1, 3)
        return normals[corner_points]

    return run


def deviation(normals, expected) -> tuple[float, float]:
    error = metrics.angles_deg(np.asarray(normals, np.float64).reshape(-1, 3), expected.reshape(-1, 3))
    return float(error.max()), float(np.percentile(error, 99))


def bench_mesh(name: str, queue, bandwidth_gbps: float, reference_max: int, rounds: int) -> dict:
    label, vertices64, faces = standard_mesh(name)
    vertices = vertices64.astype(np.float32)
    n_vertices, n_faces = len(vertices), len(faces)
    floor_ms = 1e3 * corner_floor_bytes(n_vertices, n_faces) / (bandwidth_gbps * 1e9)
    result = {"mesh": label, "vertices": n_vertices, "faces": n_faces, "floor_ms": floor_ms, "one_time": {}}
    result["rows"], result["accuracy"] = [], []
    print(f"\n## {label}: V = {n_vertices:,}, F = {n_faces:,}; floor {floor_ms:.2f} ms", flush=True)

    # the layouts are built where a call would build them (on the device where it can): reading
    # the Topology's attributes directly would build them with host numpy instead
    t0 = time.perf_counter()
    topology = clnormals.Topology(faces, n_vertices)
    clnormals.corner_normals(vertices, topology, crease_angle=CREASE, queue=queue)
    result["one_time"]["topology + first call (its layouts built)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    clnormals.corner_normals(vertices, topology, crease_angle=CREASE, queue=queue)
    result["one_time"]["second call (cluster layout built)"] = time.perf_counter() - t0
    adopted_vertices, adopted_faces, _ = clnormals.reorder_mesh(vertices, faces)
    topology_adopted = clnormals.Topology(adopted_faces, n_vertices)
    out = np.empty((n_faces, 3, 3), np.float32)
    crease_share = {}
    for rule in clnormals.RULES:
        kinds = np.empty(n_vertices, np.uint8)  # how many vertices take the crease path
        device = shared_workspace(topology, queue.context)
        clnormals.corner_normals(vertices, topology, crease_angle=CREASE, rule=rule, queue=queue)
        cl.enqueue_copy(queue, kinds, device.scratch("corner_kinds", n_vertices), is_blocking=True)
        crease_share[rule] = {
            "one normal": float(np.mean(kinds == 0)),
            "per slot": float(np.mean(kinds == 1)),
            "loop": float(np.mean(kinds == 2)),
        }
    result["vertex_paths"] = crease_share
    print(f"  vertex paths: {crease_share}")

    cases = {}
    for rule in clnormals.RULES:
        cases[f"clnormals {rule}"] = lambda r=rule: clnormals.corner_normals(
            vertices, topology, crease_angle=CREASE, rule=r, queue=queue
        )
        cases[f"clnormals {rule}, out="] = lambda r=rule: clnormals.corner_normals(
            vertices, topology, crease_angle=CREASE, rule=r, queue=queue, out=out
        )
        cases[f"clnormals {rule}, reorder_mesh'd, out="] = lambda r=rule: clnormals.corner_normals(
            adopted_vertices, topology_adopted, crease_angle=CREASE, rule=r, queue=queue, out=out
        )
        cases[f"  device only: {rule}"] = device_only(queue, topology, vertices, rule)
    cases["clnormals cone, angle weighting"] = lambda: clnormals.corner_normals(
        vertices, topology, crease_angle=CREASE, weighting="angle", queue=queue
    )
    cases["clnormals cone, raw faces (one-off)"] = lambda: clnormals.corner_normals(
        vertices, faces, crease_angle=CREASE, queue=queue
    )
    triangles = vertices[faces]
    cases["weld (3F soup points)"] = lambda: clnormals.weld(triangles.reshape(-1, 3))
    cases["soup_normals cone (weld + topology + kernels)"] = lambda: clnormals.soup_normals(
        triangles, crease_angle=CREASE, queue=queue
    )
    # libigl gets the same float32-rounded positions as everything else, in float64
    peers = {"libigl per_corner_normals (cone, area)": libigl_case(vertices.astype(np.float64), faces)}
    peers["vtk vtkPolyDataNormals split (fan, uniform)"] = vtk_case(vertices, faces)
    if n_vertices <= reference_max:
        for rule in clnormals.RULES:
            peers[f"numpy reference {rule} (f64)"] = lambda r=rule: specification.corner_normals(
                vertices64, faces, CREASE, "area", r
            )
    shuffle = np.random.default_rng(0).permutation(n_vertices)
    shuffled_vertices = np.ascontiguousarray(vertices[shuffle])
    shuffled_topology = clnormals.Topology(np.argsort(shuffle).astype(np.int32)[faces], n_vertices)
    cases["clnormals cone, shuffled mesh, out="] = lambda: clnormals.corner_normals(
        shuffled_vertices, shuffled_topology, crease_angle=CREASE, queue=queue, out=out
    )
    cases["clnormals vertex normals (for the ratio)"] = lambda: clnormals.vertex_normals(
        vertices, topology, queue=queue
    )
    everything = {**cases, **{k: v for k, v in peers.items() if v is not None}}
    calls = {
        case: (fn, rounds if case.startswith(("clnormals", "  device")) else min(3, rounds))
        for case, fn in everything.items()
    }
    # two warm-up calls: a Topology's cluster layout is built by its second call
    seconds = interleaved_seconds(calls, rounds, {case: (lambda f=fn: (f(), f())) for case, fn in everything.items()})
    for case, values in seconds.items():
        ms = [1e3 * x for x in values]
        timing = {"median_ms": statistics.median(ms), "min_ms": min(ms), "reps": len(ms)}
        result["rows"].append({"case": case, **timing})
        print(f"  {case:48s} {timing['median_ms']:9.2f} ms (min {timing['min_ms']:8.2f}, {timing['reps']} rounds)")

    # accuracy, against the reference of each one's own rule and weighting (small meshes only)
    if n_vertices <= reference_max:
        expected = {
            (rule, w): specification.corner_normals(vertices.astype(np.float64), faces, CREASE, w, rule)
            for rule, w in (("cone", "area"), ("fan", "area"), ("fan", "uniform"))
        }
        checks = {
            "clnormals cone": (clnormals.corner_normals(vertices, topology, crease_angle=CREASE), ("cone", "area")),
            "clnormals fan": (
                clnormals.corner_normals(vertices, topology, crease_angle=CREASE, rule="fan"),
                ("fan", "area"),
            ),
        }
        if peers["libigl per_corner_normals (cone, area)"] is not None:
            checks["libigl (cone, area)"] = (peers["libigl per_corner_normals (cone, area)"](), ("cone", "area"))
        if peers["vtk vtkPolyDataNormals split (fan, uniform)"] is not None:
            checks["vtk split (fan, uniform)"] = (
                peers["vtk vtkPolyDataNormals split (fan, uniform)"](),
                ("fan", "uniform"),
            )
        for case, (normals, key) in checks.items():
            max_deg, p99_deg = deviation(normals, expected[key])
            result["accuracy"].append({"case": case, "reference": key, "max_deg": max_deg, "p99_deg": p99_deg})
            print(f"  accuracy {case:28s} vs reference {key}: max {max_deg:.2g} deg, p99 {p99_deg:.2g} deg")
    return result


def table(result: dict) -> str:
    base = next(r for r in result["rows"] if r["case"] == "clnormals cone")["median_ms"]
    lines = [
        f"### {result['mesh']}: V = {result['vertices']:,}, F = {result['faces']:,}, floor {result['floor_ms']:.2f} ms",
        "",
        "| case | median ms | min ms | x floor | vs clnormals cone |",
        "|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        m = row["median_ms"]
        lines.append(
            f"| {row['case'].strip()} | {m:.2f} | {row['min_ms']:.2f} | {m / result['floor_ms']:.1f} | {m / base:.2f} |"
        )
    lines += ["", "one-time: " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in result["one_time"].items())]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--sizes", nargs="+", default=["bunny", "bunny-sub2", "bunny-sub3"], choices=list(STANDARD_SIZES)
    )
    parser.add_argument("--reference-max", type=int, default=600_000)
    parser.add_argument("--rounds", type=int, default=9, help="interleaved rounds (default 9)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    info = machine()
    print("\n".join(f"{k}: {v}" for k, v in info.items()))
    bandwidth = copy_bandwidth()
    print(f"memory bandwidth (numpy copy): median {bandwidth['median_GBps']:.1f} GB/s")
    queue = default_queue()
    results = [
        bench_mesh(name, queue, bandwidth["median_GBps"], args.reference_max, args.rounds) for name in args.sizes
    ]
    print()
    for result in results:
        print(table(result) + "\n")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "corner_normals.json").write_text(
        json.dumps({"machine": info, "bandwidth": bandwidth, "results": results}, indent=1)
    )


if __name__ == "__main__":
    main()
