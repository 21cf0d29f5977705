"""Benchmark: the cold path.  One-shot calls (no Topology kept), a Topology
built and used once, the steady call for scale, VTK's filters as the peer,
a first call in a fresh process, and the command on one file.

    python benchmarks/cold_path.py [--sizes bunny bunny-sub2 bunny-sub3] [--rounds 7] [--out DIR]

In-process cases are interleaved in rounds (benchmarks/common.py) at each
size; the process cases (first call, command) run as subprocesses, also in
rounds.  Prints median ms and ratios to VTK's filter alone (its polydata
prepared once, outside the timing), and the copy bandwidth of the same run;
writes ``cold_path.json`` to --out (default benchmarks/results/).
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import clnormals
from clnormals.backends.opencl import default_queue

try:  # the script runs from anywhere
    from benchmarks.common import (
        SHARED_MESHES,
        copy_bandwidth,
        interleaved_seconds,
        machine,
        standard_mesh,
        vtk_point_normals,
        vtk_polydata,
    )
    from benchmarks.corner_normals import CREASE, vtk_case
except ImportError:
    from common import (
        SHARED_MESHES,
        copy_bandwidth,
        interleaved_seconds,
        machine,
        standard_mesh,
        vtk_point_normals,
        vtk_polydata,
    )
    from corner_normals import CREASE, vtk_case

VTK_FILTER = "VTK vtkTriangleMeshPointNormals, filter alone"


def vtk_cases(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """VTK's point-normal filter alone and with its polydata built from numpy,
    and vtkPolyDataNormals splitting at CREASE (benchmarks/corner_normals.py's
    case: corner normals, fan rule)."""
    try:
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:
        return {}
    filter_alone = vtk_point_normals(vertices, faces)

    def from_numpy():
        fresh = vtk.vtkTriangleMeshPointNormals()
        fresh.SetInputData(vtk_polydata(vertices, faces))
        fresh.Update()
        return vtk_to_numpy(fresh.GetOutput().GetPointData().GetNormals())

    return {
        VTK_FILTER: filter_alone,
        "VTK vtkTriangleMeshPointNormals, polydata from numpy": from_numpy,
        "VTK vtkPolyDataNormals splitting (corner normals)": vtk_case(vertices, faces),
    }


def libigl_case(vertices64: np.ndarray, faces: np.ndarray) -> dict:
    try:
        import igl
    except ImportError:
        return {}
    faces64 = np.ascontiguousarray(faces, np.int64)
    return {"libigl per_corner_normals": lambda: igl.per_corner_normals(vertices64, faces64, CREASE)}


def mesh_cases(vertices64: np.ndarray, faces: np.ndarray, queue) -> dict:
    """The library's cold cases on the mesh as loaded (float64 vertices,
    int64 faces) and as float32 vertices."""
    vertices = vertices64.astype(np.float32)
    kept = clnormals.Topology(faces, len(vertices))
    clnormals.vertex_normals(vertices, kept, queue=queue)

    def topology_and_first(**options):
        def run():
            topology = clnormals.Topology(faces, len(vertices))
            return clnormals.vertex_normals(vertices, topology, queue=queue, **options)

        return run

    def topology_and_two_calls():
        topology = clnormals.Topology(faces, len(vertices))
        clnormals.vertex_normals(vertices, topology, queue=queue)
        return clnormals.vertex_normals(vertices, topology, queue=queue)  # builds the cluster layout

    return {
        "one-shot vertex_normals(V, F), float64 V and int64 F as loaded": lambda: clnormals.vertex_normals(
            vertices64, faces, queue=queue
        ),
        "one-shot vertex_normals(V, F), float32 V": lambda: clnormals.vertex_normals(vertices, faces, queue=queue),
        "Topology(F, V) + first vertex_normals (rows kernel)": topology_and_first(),
        "Topology(F, V) + cluster layout + first vertex_normals (method='clusters')": topology_and_first(
            method="clusters"
        ),
        "Topology(F, V) + two vertex_normals (the second builds the cluster layout)": topology_and_two_calls,
        "steady vertex_normals, Topology reused": lambda: clnormals.vertex_normals(vertices, kept, queue=queue),
        "one-shot corner_normals(V, F, 30), cone": lambda: clnormals.corner_normals(
            vertices, faces, crease_angle=CREASE, queue=queue
        ),
        "one-shot corner_normals(V, F, 30), fan": lambda: clnormals.corner_normals(
            vertices, faces, crease_angle=CREASE, rule="fan", queue=queue
        ),
    }


def bench_size(name: str, rounds: int, queue) -> dict:
    label, vertices64, faces = standard_mesh(name)
    print(f"\n## {label}: V = {len(vertices64):,}, F = {len(faces):,}", flush=True)
    cases = mesh_cases(vertices64, faces, queue)
    cases.update(vtk_cases(vertices64, faces))
    cases.update(libigl_case(vertices64, faces))
    seconds = interleaved_seconds({case: (fn, rounds) for case, fn in cases.items()}, rounds)
    medians = {case: 1e3 * statistics.median(times) for case, times in seconds.items()}
    peer = medians.get(VTK_FILTER)
    print(f"| case | median ms | x {VTK_FILTER} |\n|---|---|---|")
    for case, ms in medians.items():
        ratio = f"{ms / peer:.2f}" if peer else "-"
        print(f"| {case} | {ms:.1f} | {ratio} |", flush=True)
    return {"mesh": label, "vertices": len(vertices64), "faces": len(faces), "median_ms": medians}


_FIRST_CALL = """
import sys, time
t0 = time.perf_counter()
import numpy as np, clnormals
from clnormals.backends.opencl import default_queue
data = np.load(sys.argv[1])
vertices, faces = data["vertices"], data["faces"]
t1 = time.perf_counter()
queue = default_queue()
t2 = time.perf_counter()
clnormals.vertex_normals(vertices, faces, queue=queue)
t3 = time.perf_counter()
again = []
for _ in range(5):
    start = time.perf_counter()
    clnormals.vertex_normals(vertices, faces, queue=queue)
    again.append(time.perf_counter() - start)
again.sort()
print(t1 - t0, t2 - t1, t3 - t2, again[2])
"""

_TRIMESH_ROUND_TRIP = """
import sys, trimesh
mesh = trimesh.load(sys.argv[1], process=False, force="mesh")
mesh.export(sys.argv[2])
"""


def process_cases(rounds: int) -> dict:
    """A first call in fresh processes (the second of two onwards: the program
    caches are warm), and the command on the bunny file against trimesh
    loading and saving it."""
    results = {}
    # The processes read clnormals' bytecode as they read trimesh's and numpy's:
    # pip compiles a package's at install, and an editable checkout's is written
    # on first import, except where PYTHONDONTWRITEBYTECODE is set (as on this
    # project's machines), which would make every process compile clnormals'
    # ~40 modules from source (~60-100 ms) while its peers' come compiled.
    compileall.compile_dir(Path(clnormals.__file__).parent, quiet=1)
    label, vertices64, faces = standard_mesh("bunny")
    with tempfile.TemporaryDirectory() as folder:
        mesh_file = Path(folder) / "mesh.npz"
        np.savez(mesh_file, vertices=vertices64, faces=faces)
        runs = []
        for _ in range(rounds + 1):
            output = subprocess.run(
                [sys.executable, "-c", _FIRST_CALL, str(mesh_file)], capture_output=True, text=True, check=True
            )
            runs.append([1e3 * float(x) for x in output.stdout.split()])
        runs = runs[1:]  # the first process may fill the caches
        names = ("imports + load", "default queue", "first call", "one-shot, warm")
        results["first call in a fresh process"] = {
            "mesh": label,
            **{name: statistics.median(run[i] for run in runs) for i, name in enumerate(names)},
        }
        obj = SHARED_MESHES / "stanford-bunny.obj"
        if obj.is_file():
            command = [sys.executable, "-m", "clnormals", str(obj), "-o", str(Path(folder) / "out.glb")]
            trimesh_only = [sys.executable, "-c", _TRIMESH_ROUND_TRIP, str(obj), str(Path(folder) / "plain.glb")]
            seconds = {"clnormals FILE -o out.glb": [], "trimesh load + export": []}
            subprocess.run(command, capture_output=True, check=True)
            for _ in range(rounds):
                for case, argv in zip(seconds, (command, trimesh_only), strict=True):
                    t0 = time.perf_counter()
                    subprocess.run(argv, capture_output=True, check=True)
                    seconds[case].append(time.perf_counter() - t0)
            results["command on stanford-bunny.obj"] = {
                case: 1e3 * statistics.median(times) for case, times in seconds.items()
            }
    first = results["first call in a fresh process"]
    print(
        f"\n## first call in a fresh process ({label}), median of {rounds}: imports + load "
        f"{first['imports + load']:.0f} ms, default queue {first['default queue']:.0f} ms, first call "
        f"{first['first call']:.1f} ms, then {first['one-shot, warm']:.1f} ms warm"
    )
    if "command on stanford-bunny.obj" in results:
        timed = results["command on stanford-bunny.obj"]
        command_ms, trimesh_ms = timed["clnormals FILE -o out.glb"], timed["trimesh load + export"]
        print(
            f"## command on stanford-bunny.obj: {command_ms:.0f} ms; trimesh load + export "
            f"{trimesh_ms:.0f} ms ({command_ms / trimesh_ms:.2f}x)"
        )
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", default=["bunny", "bunny-sub2", "bunny-sub3"])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = parser.parse_args(argv)
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    queue = default_queue()
    report = {"machine": machine()}
    bandwidth = copy_bandwidth()
    report["copy_bandwidth_GBps"] = bandwidth["median_GBps"]
    print(f"# cold path; {report['machine']['machine']}; copy bandwidth {bandwidth['median_GBps']:.1f} GB/s")
    report["sizes"] = [bench_size(name, args.rounds, queue) for name in args.sizes]
    report["processes"] = process_cases(args.rounds)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "cold_path.json").write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
