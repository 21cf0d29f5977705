"""Shared by the benchmark scripts: the standard meshes, timing, the
memory-bandwidth floor, and a description of the machine."""

from __future__ import annotations

import contextlib
import gc
import os
import platform
import random
import statistics
import time
from pathlib import Path

import numpy as np
import trimesh

SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
CACHE = Path(os.environ.get("CLNORMALS_BENCH_CACHE", Path.home() / ".cache" / "clnormals-bench"))
STANDARD_SIZES = {"bunny": 0, "bunny-sub2": 2, "bunny-sub3": 3, "bunny-sub4": 4}


def base_mesh() -> tuple[str, np.ndarray, np.ndarray]:
    """The Stanford bunny from ../shared/meshes, or a procedural stand-in."""
    path = SHARED_MESHES / "stanford-bunny.obj"
    if path.is_file():
        mesh = trimesh.load(path, process=False, force="mesh")
        return "bunny", np.asarray(mesh.vertices), np.asarray(mesh.faces)
    sphere = trimesh.creation.icosphere(subdivisions=6)  # 40,962 vertices
    return "icosphere6", np.asarray(sphere.vertices), np.asarray(sphere.faces)


def standard_mesh(name: str) -> tuple[str, np.ndarray, np.ndarray]:
    """A standard size: the bunny subdivided k times with trimesh.remesh.subdivide
    (file order kept), cached as .npz."""
    base, vertices, faces = base_mesh()
    level = STANDARD_SIZES[name]
    label = base if level == 0 else f"{base}-sub{level}"
    cached = CACHE / f"{label}.npz"
    if cached.is_file():
        data = np.load(cached)
        return label, data["vertices"], data["faces"]
    for _ in range(level):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(cached, vertices=vertices, faces=faces)
    return label, vertices, faces


def vtk_polydata(vertices: np.ndarray, faces: np.ndarray):
    """VTK polydata of a mesh (float32 points, int64 connectivity), as the
    benchmarks hand it to VTK's filters; ImportError without vtk."""
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray

    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(np.ascontiguousarray(vertices, np.float32), deep=True))
    cells = vtk.vtkCellArray()
    offsets = numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64), deep=True)
    cells.SetData(offsets, numpy_to_vtkIdTypeArray(np.ascontiguousarray(faces, np.int64).ravel(), deep=True))
    poly = vtk.vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(cells)
    return poly


def vtk_point_normals(vertices: np.ndarray, faces: np.ndarray):
    """VTK's ``vtkTriangleMeshPointNormals`` filter alone (its polydata built
    once, outside the timing) as a function that recomputes and returns the
    (V, 3) normals; None without vtk."""
    try:
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:
        return None
    poly = vtk_polydata(vertices, faces)
    point_normals = vtk.vtkTriangleMeshPointNormals()
    point_normals.SetInputData(poly)

    def run():
        poly.Modified()
        point_normals.Update()
        return vtk_to_numpy(point_normals.GetOutput().GetPointData().GetNormals())

    return run


COLLECT_EACH_CALL = os.environ.get("CLNORMALS_BENCH_COLLECT_EACH_CALL") == "1"
"""Whether the timing helpers run ``gc.collect()`` before each timed call,
as they did until the fifteenth session, rather than keep the collector off
while they time (timeit's way; the default).  A full collection walks every
Python object of the process (~184k with the peers loaded) and leaves the
caches to the collector: it added ~0.55 ms to a bunny call of clnormals
and as much to one of VTK's filter (1.05 against 0.49 ms and 1.47 against
0.93, back to back), a cost of the harness that no caller's loop pays
(docs/performance.md, Vertex normals, "Fifteenth session").  Set
CLNORMALS_BENCH_COLLECT_EACH_CALL=1 to time as before."""


@contextlib.contextmanager
def collector_paused():
    """No garbage collection inside the block (one before it), unless
    COLLECT_EACH_CALL.  The calls timed here leave no cyclic garbage
    (300 vertex and corner normal calls, 50 one-shot calls and Topologies:
    gc.collect() found 0 objects after them)."""
    if COLLECT_EACH_CALL:
        yield
        return
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _before_call() -> None:
    if COLLECT_EACH_CALL:
        gc.collect()


def time_call(fn, *, min_reps: int = 5, max_reps: int = 50, budget_s: float = 2.0, warmup: int = 1) -> dict:
    """Median and min wall time (ms) of fn() over repetitions after warm-ups
    (the collector paused: collector_paused)."""
    for _ in range(warmup):
        fn()
    times = []
    with collector_paused():
        start = time.perf_counter()
        while len(times) < min_reps or (len(times) < max_reps and time.perf_counter() - start < budget_s):
            _before_call()
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return {"median_ms": 1e3 * statistics.median(times), "min_ms": 1e3 * min(times), "reps": len(times)}


def interleaved_seconds(calls: dict, rounds: int, warm_ups: dict | None = None) -> dict[str, list[float]]:
    """Wall seconds of each call of ``{name: (fn, n_calls)}``, timed in
    rounds: call r of every case runs before call r + 1 of any, so that a
    slow spell of this shared machine hits all cases alike rather than one.
    Each round runs the cases in its own order (shuffled, seeded by the
    round), so that no case always follows the same one: a call after its
    own library's cases finds its code in the caches, one after a peer's
    does not (at the bunny, clnormals 0.71 ms after its own cases against
    VTK's 1.58 after trimesh's; 0.64 against 1.04-1.08 alternated pairwise).
    Each case is warmed up first by ``warm_ups[name]()`` (default: ``fn()``).
    The collector is paused while they run (collector_paused)."""
    warm_ups = warm_ups or {}
    for name, (fn, _) in calls.items():
        warm_ups.get(name, fn)()
    seconds: dict[str, list[float]] = {name: [] for name in calls}
    names = list(calls)
    with collector_paused():
        for round_ in range(rounds):
            random.Random(round_).shuffle(names)
            for name in names:
                fn, n_calls = calls[name]
                if round_ >= n_calls:
                    continue
                _before_call()
                t0 = time.perf_counter()
                fn()
                seconds[name].append(time.perf_counter() - t0)
    return seconds


def copy_bandwidth(nbytes: int = 1 << 30, reps: int = 5) -> dict:
    """Memory bandwidth of a single-threaded numpy copy of ``nbytes``
    (bytes read + bytes written per second), as the floor's denominator."""
    source = np.ones(nbytes // 8)
    target = np.zeros_like(source)
    np.copyto(target, source)
    rates = []
    for _ in range(reps):
        t0 = time.perf_counter()
        np.copyto(target, source)
        rates.append(2 * nbytes / (time.perf_counter() - t0))
    return {"bytes": nbytes, "median_GBps": statistics.median(rates) / 1e9, "best_GBps": max(rates) / 1e9}


def floor_bytes(n_vertices: int, n_faces: int) -> int:
    """Fewest bytes one recomputation moves: positions read (12 B/V), faces
    read (12 B/F), normals written (12 B/V); ~48 B/V for F ~ 2V."""
    return 24 * n_vertices + 12 * n_faces


def machine() -> dict:
    import pyopencl as cl

    import clnormals

    try:
        from clnormals.backends.opencl import default_queue, default_reason

        device = default_queue().device
        device_text = f"{device.name.strip()} on {device.platform.version.strip()} ({default_reason()})"
    except Exception as error:  # a benchmark still reports the numpy side
        device_text = f"no OpenCL device: {error}"
    return {
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} logical CPUs",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pyopencl": cl.VERSION_TEXT,
        "trimesh": trimesh.__version__,
        "clnormals": clnormals.__version__,
        "device": device_text,
        "load_average": os.getloadavg(),
        "garbage_collector": "collected before each timed call" if COLLECT_EACH_CALL else "paused while timing",
    }


def twisted(vertices: np.ndarray, t: int) -> np.ndarray:
    """Frame t of a deforming-mesh benchmark: (V, 3) float32 ``vertices``
    twisted about z, by an angle that grows with height and varies with t
    (frame t from t alone, so that any process can make any frame)."""
    z = vertices[:, 2]
    angle = 0.8 * np.sin(0.05 * t) * (z - z.min()) / np.ptp(z)
    c, s = np.cos(angle), np.sin(angle)
    x, y = vertices[:, 0], vertices[:, 1]
    return np.column_stack([c * x - s * y, s * x + c * y, z]).astype(np.float32)
