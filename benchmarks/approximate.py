"""Benchmark: normals without adjacency (sphere, implicit, transforms) and
concavity signs, with their accuracy.

    python benchmarks/approximate.py [--out DIR]

* concavity_signs on the Stanford bunny (35k vertices x 70k faces, brute
  force) and on spot, OpenCL against the numpy reference;
* sphere_normals, implicit_normals (built-in sphere, central differences)
  and transform_normals at 2.22M vertices (bunny-sub3), OpenCL against
  numpy, median ms;
* accuracy: transform_normals of area-weighted vertex normals against the
  normals of the transformed mesh (random affine maps, reflections
  included), built-ins against their analytic gradients;
* approximation_error of the sphere approximation on a sphere-like and a
  concave mesh (spot, the bunny), with and without concavity signs.

Writes ``approximate.json`` to --out (default benchmarks/results/).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

import clnormals
from clnormals import implicit, metrics
from clnormals.backends.opencl import default_queue

try:  # the script runs from anywhere
    from benchmarks.common import SHARED_MESHES, machine, standard_mesh, time_call
except ImportError:
    from common import SHARED_MESHES, machine, standard_mesh, time_call
try:  # the analytic oracles live with the tests, in the checkout's root
    from tests import oracles
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests import oracles


def real_mesh(name: str):
    """A welded real mesh from ../shared/meshes, or None."""
    path = SHARED_MESHES / name
    if not path.exists():
        return None
    mesh = trimesh.load(path, process=False, force="mesh")
    vertices, index = clnormals.weld(mesh.vertices)
    return vertices, index[mesh.faces]


def concavity(results: dict) -> None:
    print("\n## concavity_signs (brute force, exact integer predicates)")
    for name in ("spot.obj", "stanford-bunny.obj"):
        mesh = real_mesh(name)
        if mesh is None:
            print(f"  {name}: not found in {SHARED_MESHES}, skipped")
            continue
        vertices, faces = mesh
        clnormals.concavity_signs(vertices[:3], [[0, 1, 2]])  # build the program
        t0 = time.perf_counter()
        signs = clnormals.concavity_signs(vertices, faces)
        opencl_s = time.perf_counter() - t0
        row = {"mesh": name, "vertices": len(vertices), "faces": len(faces), "opencl_s": opencl_s}
        row["negative"] = int((signs == -1).sum())
        if len(vertices) * len(faces) <= 2e7:
            t0 = time.perf_counter()
            expected = clnormals.concavity_signs(vertices, faces, backend="numpy")
            row["numpy_s"] = time.perf_counter() - t0
            row["equal_to_reference"] = bool(np.array_equal(signs, expected))
        results.setdefault("concavity", []).append(row)
        pairs = len(vertices) * len(faces)
        print(
            f"  {name}: {len(vertices):,} x {len(faces):,} = {pairs:.3g} tests: OpenCL {opencl_s:.2f} s "
            f"({1e9 * opencl_s / pairs:.2f} ns/test), {row['negative']} vertices -1"
            + (f"; numpy {row['numpy_s']:.2f} s, equal: {row['equal_to_reference']}" if "numpy_s" in row else "")
        )


def speed(results: dict) -> None:
    label, vertices64, faces = standard_mesh("bunny-sub3")
    vertices = vertices64.astype(np.float32)
    normals = clnormals.vertex_normals(vertices, faces)
    matrix = np.array([[2.0, 0.3, 0.0, 1.0], [0.0, -1.0, 0.5, 0.0], [0.2, 0.0, 0.7, 3.0], [0, 0, 0, 1]])
    center, radius = clnormals.fit_sphere(vertices)
    cases = {
        "sphere_normals (OpenCL)": lambda: clnormals.sphere_normals(vertices, center),
        "sphere_normals (numpy reference)": lambda: clnormals.sphere_normals(vertices, center, backend="numpy"),
        "implicit_normals, built-in sphere, central differences": lambda: clnormals.implicit_normals(
            vertices, "sphere", params={"center": center, "radius": radius}
        ),
        "transform_normals (OpenCL)": lambda: clnormals.transform_normals(normals, matrix),
        "transform_normals (numpy reference)": lambda: clnormals.transform_normals(normals, matrix, backend="numpy"),
        "vertex_normals of the mesh, raw faces (for scale)": lambda: clnormals.vertex_normals(vertices, faces),
    }
    print(f"\n## per-vertex approximations, {label}: {len(vertices):,} vertices (median ms, host to host)")
    rows = []
    for case, fn in cases.items():
        timing = time_call(fn, min_reps=3, max_reps=20, budget_s=3.0)
        rows.append({"case": case, **timing})
        print(f"  {case:58s} {timing['median_ms']:9.2f} ms (min {timing['min_ms']:.2f})")
    results["speed"] = {"mesh": label, "vertices": len(vertices), "rows": rows}


def accuracy(results: dict) -> None:
    print("\n## accuracy (degrees)")
    rng = np.random.default_rng(0)
    sphere = trimesh.creation.icosphere(4)
    vertices = (sphere.vertices * (1 + 0.1 * rng.standard_normal((len(sphere.vertices), 1)))).astype(np.float32)
    faces = sphere.faces
    normals = clnormals.vertex_normals(vertices, faces)
    worst = 0.0
    for k in range(20):
        matrix = np.eye(4)
        matrix[:3, :3] = rng.standard_normal((3, 3)) + 2 * np.eye(3) * (-1) ** k
        matrix[:3, 3] = rng.standard_normal(3)
        moved = (vertices.astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]).astype(np.float32)
        expected = clnormals.vertex_normals(moved, faces)
        good = metrics.condition_numbers(moved.astype(np.float64), faces, "area") <= 100
        error = metrics.angles_deg(clnormals.transform_normals(normals, matrix)[good], expected[good])
        worst = max(worst, float(error.max()))
    results["transform_max_deg"] = worst
    print(f"  transform_normals vs the transformed mesh's area normals, 20 random affine maps: max {worst:.2e}")
    params = {
        "sphere": {"center": (0.3, 0.3, 0.3), "radius": 2.0},
        "ellipsoid": {"center": (0.3, 0.3, 0.3), "radii": (1.0, 2.0, 3.0)},
        "plane": {"normal": (1.0, 2.0, -0.5)},
        "cylinder": {"axis": (0.0, 1.0, 1.0), "radius": 2.0},
        "torus": {"major": 3.0, "minor": 1.0},
    }
    results["implicit_max_deg"] = {}
    for name, given in params.items():
        _, _, resolved = implicit.resolve(name, None, given)
        # a mesh close to the surface: points on it, jittered by 1% of its size
        points = oracles.implicit_surface_points(name, resolved, n=20000, noise=0.01).astype(np.float32)
        error = metrics.angles_deg(
            clnormals.implicit_normals(points, name, params=given),
            oracles.implicit_gradients(name, points, resolved),
        )
        results["implicit_max_deg"][name] = float(error.max())
        print(f"  implicit {name:9s} (central differences) vs analytic gradient: max {error.max():.2e}")


def adequacy(results: dict) -> None:
    print("\n## approximation_error of sphere_normals (degrees)")
    rows = []
    for name in ("spot.obj", "stanford-bunny.obj"):
        mesh = real_mesh(name)
        if mesh is None:
            continue
        vertices, faces = mesh
        center, _ = clnormals.fit_sphere(vertices)
        signs = clnormals.concavity_signs(vertices, faces, center)
        for label, signed in (("no signs", None), ("concavity signs", signs)):
            report = clnormals.approximation_error(vertices, faces, clnormals.sphere_normals(vertices, center, signed))
            rows.append({"mesh": name, "signs": label, **{k: report[k] for k in ("mean", "p50", "p95", "max")}})
            print(
                f"  {name:20s} {label:16s} mean {report['mean']:6.1f}  p50 {report['p50']:6.1f}  "
                f"p95 {report['p95']:6.1f}  max {report['max']:6.1f}"
            )
    results["adequacy"] = rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    info = machine()
    print("\n".join(f"{k}: {v}" for k, v in info.items()))
    default_queue()
    results: dict = {"machine": info}
    concavity(results)
    accuracy(results)
    adequacy(results)
    speed(results)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "approximate.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
