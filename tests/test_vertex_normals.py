"""OpenCL vertex normals: analytic truths, invariants, and agreement with the
float64 reference on procedural, random and real meshes (outputs poisoned)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import clnormals
from clnormals import metrics
from clnormals.backends import numpy as specification

from . import oracles
from .helpers import (
    REAL_MESHES,
    angles_deg,
    assert_directions_agree,
    assert_matches_reference,
    assert_unit_or_zero,
    load_real_mesh,
    procedural_mesh,
    random_meshes,
)

WEIGHTINGS = clnormals.WEIGHTINGS
LAYOUTS = [
    ("clusters", None),
    ("clusters", "rcm"),
    ("ring", None),
    ("ring", "rcm"),
    ("fused", None),
    ("fused", "rcm"),
    ("gather", None),
    ("gather", "rcm"),
    ("stream", None),
]


def opencl_normals(vertices, faces, weighting, method="fused", reorder=None, queue=None):
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    return clnormals.vertex_normals(vertices, topology, weighting=weighting, method=method, queue=queue)


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_icosphere_normals_are_unit_positions(weighting, method, reorder, queue):
    sphere = trimesh.creation.icosphere(subdivisions=4)
    vertices = sphere.vertices.astype(np.float32)
    normals = opencl_normals(vertices, sphere.faces, weighting, method, reorder, queue)
    truth = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    expected = assert_matches_reference(normals, vertices, sphere.faces, weighting)
    # no further from the truth than the reference's own discretization error (Max's is 0)
    assert angles_deg(normals, truth).max() <= angles_deg(expected, truth).max() + 1e-3


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
def test_cube_corners(method, reorder, queue):
    box = trimesh.creation.box()
    normals = opencl_normals(box.vertices.astype(np.float32), box.faces, "angle", method, reorder, queue)
    assert np.allclose(normals, np.sign(box.vertices) / np.sqrt(3), atol=1e-6)


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_flipped_triangle(weighting, method, reorder, queue):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    up = opencl_normals(vertices, [[0, 1, 2]], weighting, method, reorder, queue)
    down = opencl_normals(vertices, [[0, 2, 1]], weighting, method, reorder, queue)
    assert np.array_equal(up, np.tile(np.float32([0, 0, 1]), (3, 1)))
    assert np.array_equal(down, np.tile(np.float32([0, 0, -1]), (3, 1)))


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_degenerate_faces_and_isolated_vertices(weighting, method, reorder, queue):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [5, 5, 5], [3, 3, 3]], np.float32)
    faces = [[0, 1, 2], [0, 1, 3], [1, 1, 2], [5, 5, 5]]  # collinear, repeated index, a point
    normals = opencl_normals(vertices, faces, weighting, method, reorder, queue)
    assert np.array_equal(normals[:3], np.tile(np.float32([0, 0, 1]), (3, 1)))
    assert np.array_equal(normals[3:], np.zeros((3, 3), np.float32))


@pytest.mark.parametrize("n_faces", [1, 2, 13, 511, 100003])
@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_procedural_meshes_of_odd_sizes(n_faces, weighting, method, reorder, queue):
    vertices, faces = procedural_mesh(n_faces, seed=n_faces)
    normals = opencl_normals(vertices, faces, weighting, method, reorder, queue)
    assert_matches_reference(normals, vertices, faces, weighting)


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_seed_oracle(weighting, queue):
    vertices, faces = procedural_mesh(80, seed=3)
    normals = clnormals.vertex_normals(vertices, faces, weighting=weighting, queue=queue)
    expected = oracles.seed_vertex_normals(vertices.astype(np.float64), faces, weighting)
    assert_directions_agree(normals, expected, 1e-3)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mesh=random_meshes(), weighting=st.sampled_from(WEIGHTINGS), layout=st.sampled_from(LAYOUTS))
def test_random_meshes_match_reference(mesh, weighting, layout):
    vertices, faces = mesh
    method, reorder = layout
    normals = opencl_normals(vertices, faces, weighting, method, reorder)
    assert_matches_reference(normals, vertices, faces, weighting)


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_rotation_equivariance(weighting, queue):
    vertices, faces = procedural_mesh(5000, seed=7)
    rotation, _ = np.linalg.qr(np.random.default_rng(1).standard_normal((3, 3)))
    rotation *= np.sign(np.linalg.det(rotation))  # a proper rotation keeps windings
    rotated = (vertices.astype(np.float64) @ rotation.T).astype(np.float32)
    kappa = metrics.condition_numbers(vertices, faces, weighting)
    good = kappa <= 100
    before = clnormals.vertex_normals(vertices, faces, weighting=weighting, queue=queue)
    after = clnormals.vertex_normals(rotated, faces, weighting=weighting, queue=queue)
    assert_directions_agree(after[good], before[good] @ rotation.T, 0.01)


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
def test_face_and_vertex_order_independence(method, reorder, queue):
    vertices, faces = procedural_mesh(3000, seed=11)
    rng = np.random.default_rng(2)
    base = opencl_normals(vertices, faces, "area", method, reorder, queue)
    shuffled_faces = opencl_normals(vertices, faces[rng.permutation(len(faces))], "area", method, reorder, queue)
    assert_directions_agree(shuffled_faces, base, 1e-3)
    perm = rng.permutation(len(vertices))
    inverse = np.argsort(perm)
    renumbered = opencl_normals(vertices[perm], inverse[faces], "area", method, reorder, queue)
    assert_directions_agree(renumbered[inverse], base, 1e-3)


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
def test_same_input_same_bits(method, reorder, queue):
    vertices, faces = procedural_mesh(20000, seed=5)
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    first = clnormals.vertex_normals(vertices, topology, method=method, weighting="angle", queue=queue)
    for _ in range(3):
        again = clnormals.vertex_normals(vertices, topology, method=method, weighting="angle", queue=queue)
        assert again.tobytes() == first.tobytes()
        assert again is not first  # every call returns a fresh array


@pytest.mark.parametrize("name", REAL_MESHES or ["(no meshes)"])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_real_meshes(name, weighting, queue):
    mesh = load_real_mesh(name)
    vertices = mesh.vertices.astype(np.float32)
    for method, reorder in LAYOUTS:
        normals = opencl_normals(vertices, mesh.faces, weighting, method, reorder, queue)
        assert_matches_reference(normals, vertices, mesh.faces, weighting)


def test_trimesh_input_and_numpy_backend(queue):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    opencl = clnormals.vertex_normals(mesh, queue=queue)
    numpy = clnormals.vertex_normals(mesh, backend="numpy")
    assert numpy.dtype == np.float32
    assert_unit_or_zero(numpy)
    assert_directions_agree(opencl, numpy, 1e-3)


def test_face_normals_match_reference(queue):
    vertices, faces = procedural_mesh(1001, seed=2)
    faces = faces.copy()
    faces[5] = [3, 3, 4]
    normals, areas = clnormals.face_normals(vertices, faces, queue=queue, return_areas=True)
    expected, expected_areas = specification.face_normals(vertices.astype(np.float64), faces)
    assert_unit_or_zero(normals)
    assert np.array_equal(normals[5], np.zeros(3, np.float32)) and areas[5] == 0
    assert_directions_agree(normals, expected.astype(np.float32), 1e-3)
    assert np.allclose(areas, expected_areas, rtol=1e-5, atol=0)
    numpy_normals = clnormals.face_normals(vertices, faces, backend="numpy")
    assert numpy_normals.dtype == np.float32 and np.allclose(numpy_normals, normals, atol=1e-5)


def _scaled_normals_agree(scale, weighting, method, reorder, queue):
    vertices, faces = procedural_mesh(5000, seed=12)
    base = opencl_normals(vertices, faces, weighting, method, reorder, queue)
    scaled_vertices = (vertices.astype(np.float64) * scale).astype(np.float32)
    scaled = opencl_normals(scaled_vertices, faces, weighting, method, reorder, queue)
    assert_unit_or_zero(scaled)
    good = metrics.condition_numbers(vertices, faces, weighting) <= 100
    assert_directions_agree(scaled[good], base[good], 1e-3)


@pytest.mark.parametrize("scale", [1e-8, 3e8])
@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_scale_invariance(scale, weighting, method, reorder, queue):
    # edges of ~2e-9 and ~8e7: the ends of the documented float32 range
    _scaled_normals_agree(scale, weighting, method, reorder, queue)


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
def test_area_weighting_below_the_squared_range(method, reorder, queue):
    # sums of ~1e-25: |sum|^2 underflows to 0, so only the kernels' rescaling
    # branch keeps these normals from coming out as zero
    _scaled_normals_agree(1e-12, "area", method, reorder, queue)


def test_auto_method_picks_by_argument(queue, monkeypatch):
    from clnormals.backends.opencl import vertex_normals as opencl_vertex_normals
    from clnormals.backends.opencl import vertex_stream

    used = []
    real = opencl_vertex_normals.vertex_normals
    monkeypatch.setattr(
        opencl_vertex_normals, "vertex_normals", lambda *a, **k: used.append(k["method"]) or real(*a, **k)
    )
    real_stream = vertex_stream.vertex_normals_stream
    monkeypatch.setattr(
        vertex_stream, "vertex_normals_stream", lambda *a, **k: used.append("stream") or real_stream(*a, **k)
    )
    vertices, faces = procedural_mesh(100)
    clnormals.vertex_normals(vertices, faces, queue=queue)
    clnormals.vertex_normals(vertices, clnormals.Topology(faces, len(vertices)), queue=queue)
    one_shot = "stream" if vertex_stream.stream_count(queue.device, len(vertices)) else "gather"
    assert used == [one_shot, "auto"]  # a Topology's "auto" is resolved per call: test_clusters


@pytest.mark.parametrize("far", [1e3, 1e5])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_sliver_triangles(far, weighting, queue):
    # the corner at the far vertex has sin ~ 7e-5 (1e3) or ~7e-7 (1e5)
    vertices = np.array([[0, 0, 0], [0, 0, 1], [23, 65.94922, far]], np.float32)
    faces = [[2, 1, 0]]
    expected = specification.vertex_normals(vertices.astype(np.float64), faces, weighting)
    # the face, stream and cluster kernels use the two shortest edges: exact to float32 precision
    for method in ("gather", "stream", "clusters"):
        robust = opencl_normals(vertices, faces, weighting, method, None, queue)
        assert_directions_agree(robust, expected, 1e-4)
    # the fused and one-ring kernels use each corner's own edges: within their
    # documented bound ~eps / sin(corner) at the sharp corner, and unit everywhere
    sine = np.linalg.norm(np.cross(vertices[1] - vertices[2], vertices[0] - vertices[2]).astype(np.float64)) / (
        np.linalg.norm(vertices[1] - vertices[2]) * np.linalg.norm(vertices[0] - vertices[2])
    )
    for method in ("fused", "ring"):
        per_corner = opencl_normals(vertices, faces, weighting, method, None, queue)
        assert_unit_or_zero(per_corner)
        assert_directions_agree(per_corner, expected, np.degrees(8 * np.finfo(np.float32).eps / sine))


def test_sliver_face_normals(queue):
    vertices = np.array([[23, 65.94922, 1e5], [0, 0, 1], [0, 0, 0]], np.float32)  # sharp corner first
    normals = clnormals.face_normals(vertices, [[0, 1, 2]], queue=queue)
    expected, _ = specification.face_normals(vertices.astype(np.float64), [[0, 1, 2]])
    assert_directions_agree(normals, expected, 1e-4)


@st.composite
def any_coordinates(draw):
    """Arbitrary float32 coordinates within the accepted bound (subnormals
    included), or a lattice mesh scaled by a power of ten from 1e-40 to 1e8."""
    shape = (draw(st.integers(1, 12)), 3)
    if draw(st.booleans()):
        elements = st.floats(-(2.0**29), 2.0**29, width=32, allow_subnormal=True)
        return draw(hnp.arrays(np.float32, shape, elements=elements))
    lattice = draw(hnp.arrays(np.float64, shape, elements=st.integers(-64, 64).map(float)))
    return (lattice * 10.0 ** draw(st.integers(-40, 6))).astype(np.float32)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    vertices=any_coordinates(), data=st.data(), weighting=st.sampled_from(WEIGHTINGS), layout=st.sampled_from(LAYOUTS)
)
def test_arbitrary_coordinates_give_unit_or_zero_rows(vertices, data, weighting, layout):
    # any accepted input: no NaN or Inf, every row unit or zero (direction
    # accuracy is the lattice test's job; tiny faces may count as zero-area)
    n_faces = data.draw(st.integers(0, 20))
    faces = data.draw(hnp.arrays(np.int64, (n_faces, 3), elements=st.integers(0, len(vertices) - 1)))
    method, reorder = layout
    assert_unit_or_zero(opencl_normals(vertices, faces, weighting, method, reorder))


SHAPES = {
    "right": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
    "sliver": [[0, 0, 0], [1, 0, 0], [1, 1e-6, 0]],
    "oblique": [[0, 0, 0], [1, 2, 3], [-3, 1, 2]],
    "obtuse sliver": [[0, 0, 0], [1, 0, 0], [-1, 1e-7, 0]],
}


@pytest.mark.parametrize("scale", [1.5e8, 1e6, 1, 1e-5, 1e-9, 1e-10, 1e-12, 1e-15, 1e-20, 1e-30, 1e-38, 1e-44])
@pytest.mark.parametrize("shape", SHAPES)
def test_no_nan_at_any_scale(scale, shape, queue):
    # the factors of every weighting are ordered and guarded so that none
    # overflows or makes 0 * Inf, down to subnormal coordinates
    vertices = (np.array(SHAPES[shape], np.float64) * scale).astype(np.float32)
    for weighting in WEIGHTINGS:
        for method, reorder in LAYOUTS:
            assert_unit_or_zero(opencl_normals(vertices, [[0, 1, 2]], weighting, method, reorder, queue))
    assert_unit_or_zero(clnormals.face_normals(vertices, [[0, 1, 2]], queue=queue))


@pytest.mark.parametrize(("method", "reorder"), LAYOUTS)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_faces_with_coincident_positions_add_exactly_nothing(weighting, method, reorder, queue):
    # distinct indices, equal positions (a collapsed edge), at arbitrary
    # (non-lattice) coordinates where products round: every rotation of such
    # a face must give an exactly zero cross product, even with fused
    # multiply-adds (found by the deforming-mesh tests)
    rng = np.random.default_rng(4)
    points = rng.standard_normal((3, 3)).astype(np.float32)
    vertices = np.vstack([points, points[[0, 1, 2]]])  # vertex 3 + i sits on vertex i
    faces = [[0, 1, 3], [1, 3, 0], [3, 0, 1], [1, 2, 4], [2, 4, 5], [5, 2, 1]]
    normals = opencl_normals(vertices, faces, weighting, method, reorder, queue)
    assert np.array_equal(normals, np.zeros_like(normals))
    corners = clnormals.corner_normals(vertices, faces, crease_angle=30.0, weighting=weighting)
    assert np.array_equal(corners, np.zeros_like(corners))


def _stream_device(queue) -> bool:
    from clnormals.backends.opencl import vertex_stream

    return vertex_stream.stream_count(queue.device, 1) > 0


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_one_shot_reads_any_integer_faces_with_the_same_bits(weighting, queue):
    # the stream kernel reads int32 and int64 faces as given; other integer
    # dtypes become int64; all must give the bits of the int32 faces
    if not _stream_device(queue):
        pytest.skip("the stream method runs on CPU devices only")
    vertices, faces = procedural_mesh(30000, seed=8)
    expected = clnormals.vertex_normals(vertices, faces.astype(np.int32), weighting=weighting, queue=queue)
    assert_matches_reference(expected, vertices, faces, weighting)
    assert len(vertices) < 2**16
    for dtype in (np.int64, np.uint32, np.uint16):
        again = clnormals.vertex_normals(vertices, faces.astype(dtype), weighting=weighting, queue=queue)
        assert again.tobytes() == expected.tobytes()
    strided = np.asfortranarray(faces)
    assert clnormals.vertex_normals(vertices, strided, weighting=weighting, queue=queue).tobytes() == expected.tobytes()


@pytest.mark.parametrize("bad", [-1, 1 << 32, (1 << 32) + 3, 1 << 62])
@pytest.mark.parametrize("where", [0, 7777, -1])
def test_one_shot_rejects_out_of_range_faces(bad, where, queue):
    # indices checked in the kernel: negatives, and int64 values whose low
    # 32 bits are in range, must not pass
    vertices, faces = procedural_mesh(20000, seed=9)
    faces = faces.copy()
    faces[where, 1] = bad
    row = where % len(faces)
    for method in ("auto", "stream", "gather"):
        if method == "stream" and not _stream_device(queue):
            continue
        with pytest.raises(ValueError, match=f"face {row} is"):
            clnormals.vertex_normals(vertices, faces, method=method, queue=queue)
    with pytest.raises(ValueError, match=f"face {row} is"):
        clnormals.vertex_normals(vertices, faces, backend="numpy")
