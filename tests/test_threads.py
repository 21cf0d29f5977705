"""Thread safety by construction: every public function called from 8
threads at once, 20 rounds in a row, gives bit for bit what it gives alone;
one NormalsPipeline shared by threads gives each frame its own result; and
every kernel launch goes through the one locked helper."""

from __future__ import annotations

import random
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import trimesh

import clnormals

ROUNDS = 20
THREADS = 8


def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(7)
    vertices = (mesh.vertices * (1 + 0.05 * rng.standard_normal((len(mesh.vertices), 1)))).astype(np.float32)
    return vertices, np.asarray(mesh.faces, np.int64)


def workloads(queue, topology, grid_points, heights, frames):
    """name -> a call returning arrays (or a tuple of them); ``topology`` is
    shared by every thread of a round (fresh per round: its lazy layouts
    race to be built)."""
    vertices, faces = frames[0], topology.faces
    normals = clnormals.vertex_normals(vertices, faces, backend="numpy")
    options = {"queue": queue}
    calls = {
        "vertex_normals, faces": lambda: clnormals.vertex_normals(vertices, faces, **options),
        "face_normals, areas": lambda: clnormals.face_normals(vertices, faces, return_areas=True, **options),
        "corner_normals, fan, faces": lambda: clnormals.corner_normals(vertices, faces, rule="fan", **options),
        "soup_normals, crease": lambda: clnormals.soup_normals(vertices[faces], crease_angle=40.0, **options),
        "grid_normals": lambda: clnormals.grid_normals(grid_points, wrap=(False, True), **options),
        "heightfield_normals": lambda: clnormals.heightfield_normals(heights, (0.1, 0.2), weighting="max", **options),
        "sphere_normals": lambda: clnormals.sphere_normals(vertices, **options),
        "implicit_normals": lambda: clnormals.implicit_normals(vertices, "sphere", **options),
        "transform_normals": lambda: clnormals.transform_normals(normals, np.diag([1.0, 2.0, -3.0]), **options),
        "concavity_signs": lambda: clnormals.concavity_signs(vertices, faces, **options),
        "approximation_error": lambda: tuple(
            np.asarray(v)
            for v in clnormals.approximation_error(vertices, faces, clnormals.sphere_normals(vertices)).values()
        ),
        "fit_sphere": lambda: tuple(np.asarray(v) for v in clnormals.fit_sphere(vertices)),
        "diagnose": lambda: tuple(clnormals.diagnose(vertices, faces).counts().values()),
        "weld": lambda: clnormals.weld(vertices[faces].reshape(-1, 3)),
        "split_vertices": lambda: clnormals.split_vertices(
            vertices, faces, clnormals.corner_normals(vertices, faces, backend="numpy")
        ),
        "reorder_mesh": lambda: clnormals.reorder_mesh(vertices, faces),
        "grid_to_mesh": lambda: clnormals.grid_to_mesh(grid_points),
        "vertex_normals_batch": lambda: clnormals.vertex_normals_batch(frames[:4], topology, **options),
        "corner_normals_batch": lambda: clnormals.corner_normals_batch(frames[:3], topology, **options),
        "own pipeline, map": lambda: tuple(
            _map(clnormals.NormalsPipeline(topology, weighting="angle", queue=queue), frames[:5])
        ),
        "numpy backend": lambda: clnormals.vertex_normals(vertices, topology, backend="numpy"),
    }
    for weighting in clnormals.WEIGHTINGS:
        for method in ("auto", "clusters", "ring", "fused", "gather"):
            calls[f"vertex_normals, Topology, {weighting}, {method}"] = lambda w=weighting, m=method: (
                clnormals.vertex_normals(vertices, topology, weighting=w, method=m, **options)
            )
    for rule in clnormals.RULES:
        calls[f"corner_normals, Topology, {rule}"] = lambda r=rule: clnormals.corner_normals(
            vertices, topology, rule=r, **options
        )
    return calls


def _map(pipe, frames):
    with pipe:
        return list(pipe.map(frames))


def flatten(result) -> list[np.ndarray]:
    if isinstance(result, (tuple, list)):
        return [array for item in result for array in flatten(item)]
    return [np.asarray(result)]


def assert_same_bits(name, actual, expected) -> None:
    actual, expected = flatten(actual), flatten(expected)
    assert len(actual) == len(expected), name
    for a, e in zip(actual, expected, strict=True):
        assert a.dtype == e.dtype and a.shape == e.shape, name
        assert a.tobytes() == e.tobytes(), f"{name}: differs from the serial call"


def test_every_public_function_from_8_threads_equals_serial(queue):
    vertices, faces = sphere()
    rng = np.random.default_rng(8)
    frames = [(vertices + 0.01 * rng.standard_normal(vertices.shape)).astype(np.float32) for _ in range(6)]
    u, v = np.meshgrid(np.linspace(0, 1, 33), np.linspace(0, 2 * np.pi, 24, endpoint=False))
    grid_points = np.stack([np.cos(v) * (1 + 0.2 * u), np.sin(v) * (1 + 0.2 * u), u], axis=-1).astype(np.float32)
    heights = np.sin(np.linspace(0, 6, 40))[:, None] * np.cos(np.linspace(0, 4, 50))[None, :]
    serial_topology = clnormals.Topology(faces, len(vertices))
    serial = {name: call() for name, call in workloads(queue, serial_topology, grid_points, heights, frames).items()}
    shuffle = random.Random(9)
    for _ in range(ROUNDS):
        topology = clnormals.Topology(faces, len(vertices))  # fresh: its layouts are built under the race
        calls = workloads(queue, topology, grid_points, heights, frames)
        names = [name for name in calls for _ in range(2)]
        shuffle.shuffle(names)
        with ThreadPoolExecutor(THREADS) as pool:
            results = list(zip(names, pool.map(lambda name, calls=calls: calls[name](), names), strict=True))
        for name, result in results:
            assert_same_bits(name, result, serial[name])


@pytest.mark.parametrize("crease_angle", [None, 30.0])
def test_one_pipeline_shared_by_threads_gives_each_frame_its_own_result(crease_angle, queue):
    vertices, faces = sphere()
    topology = clnormals.Topology(faces, len(vertices))
    rng = np.random.default_rng(10)
    frames = [(vertices + 0.02 * rng.standard_normal(vertices.shape)).astype(np.float32) for _ in range(120)]
    with clnormals.NormalsPipeline(topology, crease_angle=crease_angle, queue=queue) as pipe:
        serial = [pipe.compute(frame) for frame in frames]

        def work(indices):
            if indices[0] % 2:  # half the threads stream with map, the others submit one by one
                return list(zip(indices, pipe.map(frames[i] for i in indices), strict=True))
            return [(i, pipe.submit(frames[i]).result()) for i in indices]

        with ThreadPoolExecutor(3) as pool:
            parts = list(pool.map(work, [list(range(k, 120, 3)) for k in range(3)]))
    wrong = [i for part in parts for i, result in part if result.tobytes() != serial[i].tobytes()]
    assert not wrong, f"{len(wrong)} of 120 frames came back wrong"


def test_every_kernel_launch_goes_through_the_locked_helper():
    # kernel objects are shared by every caller of a context: setting their
    # arguments and enqueueing must happen together under buffers.launch_lock
    package = Path(clnormals.__file__).parent
    offenders = [
        f"{path.relative_to(package)}:{number}"
        for path in package.rglob("*.py")
        if path.name != "buffers.py"
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if re.search(r"\.set_args?\(|enqueue_nd_range_kernel|\.__call__\(", line)
    ]
    assert not offenders, offenders
