"""Triangle soups: welding, soup normals (smooth and crease-aware) and
splitting corner normals into an export-ready mesh."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import clnormals
from clnormals import metrics
from clnormals.backends import numpy as specification

from . import oracles
from .helpers import angles_deg, assert_corners_match_reference, assert_unit_or_zero, procedural_mesh

RULES = clnormals.RULES

# -- weld ---------------------------------------------------------------------------


def test_weld_exact_merges_bit_equal_float32_and_signed_zeros():
    points = np.array(
        [[0.0, -0.0, 1.0], [0.0, 0.0, 1.0], [0.1, 0.2, 0.3], [0.1 + 1e-12, 0.2, 0.3], [0.1 + 1e-6, 0.2, 0.3]]
    )
    unique, index = clnormals.weld(points)
    assert unique.dtype == np.float32 and index.dtype == np.int32
    assert len(unique) == 3  # -0.0 == +0.0; 1e-12 vanishes in float32; 1e-6 does not
    assert index[0] == index[1] and index[2] == index[3] != index[4]
    assert np.array_equal(unique[index], points.astype(np.float32) + np.float32(0))
    assert np.all(np.diff(unique[:, 0]) >= 0)  # sorted


def test_weld_exact_is_independent_of_input_order():
    rng = np.random.default_rng(0)
    base = rng.integers(-3, 4, size=(500, 3)).astype(np.float32)  # many repeats
    points = base[rng.integers(0, len(base), 3000)]
    unique, index = clnormals.weld(points)
    order = rng.permutation(len(points))
    unique_shuffled, index_shuffled = clnormals.weld(points[order])
    assert np.array_equal(unique, unique_shuffled)
    assert np.array_equal(index[order], index_shuffled)
    assert len(unique) == len(np.unique(points, axis=0))


def test_weld_with_tolerance_merges_chains_and_is_order_independent():
    rng = np.random.default_rng(1)
    centres = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], np.float64)
    jitter = 1e-4 * rng.standard_normal((3, 50, 3))
    points = (centres[:, None, :] + jitter).reshape(-1, 3)
    unique, index = clnormals.weld(points, tolerance=1e-4)  # 1e-4 of the ~14 diagonal: 1.4e-3
    assert len(unique) == 3
    assert np.array_equal(index, np.repeat(np.argsort(np.lexsort(centres.T[::-1])), 50))
    # representatives are input points (the lexicographically smallest of each group)
    for group in range(3):
        members = points[index == group].astype(np.float32)
        assert np.array_equal(unique[group], members[np.lexsort(members.T[::-1])[0]])
    order = rng.permutation(len(points))
    unique_shuffled, index_shuffled = clnormals.weld(points[order], tolerance=1e-4)
    assert np.array_equal(unique, unique_shuffled) and np.array_equal(index[order], index_shuffled)
    # a chain of steps below the radius is one group (documented: transitive)
    chain = np.column_stack([np.linspace(0, 1, 101), np.zeros(101), np.zeros(101)])
    assert len(clnormals.weld(chain, tolerance=0.011)[0]) == 1
    assert len(clnormals.weld(chain, tolerance=0.009)[0]) == 101


@pytest.mark.parametrize(
    ("points", "tolerance", "error", "message"),
    [
        (np.zeros((2, 2)), 0.0, ValueError, "points must have shape"),
        (np.array([[0, 0, np.nan]]), 0.0, ValueError, "points must be finite"),
        (np.zeros((2, 3)), -1.0, ValueError, "tolerance must be >= 0"),
        (np.zeros((2, 3)), float("inf"), ValueError, "tolerance must be finite"),
    ],
)
def test_weld_refuses_bad_input(points, tolerance, error, message):
    with pytest.raises(error, match=message):
        clnormals.weld(points, tolerance)


def test_weld_empty_and_single():
    unique, index = clnormals.weld(np.zeros((0, 3)))
    assert unique.shape == (0, 3) and index.shape == (0,)
    unique, index = clnormals.weld([[1.0, 2.0, 3.0]], tolerance=0.5)
    assert unique.tolist() == [[1.0, 2.0, 3.0]] and index.tolist() == [0]


# -- soup normals -----------------------------------------------------------------------


def soup_of(mesh) -> np.ndarray:
    return mesh.vertices[mesh.faces].astype(np.float32)


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
@pytest.mark.parametrize("rule", RULES)
def test_cube_soup(rule, backend):
    box = trimesh.creation.box()
    triangles = soup_of(box)
    sharp = clnormals.soup_normals(triangles, crease_angle=30.0, rule=rule, backend=backend)
    assert sharp.shape == triangles.shape and sharp.dtype == np.float32
    assert np.allclose(sharp, box.face_normals[:, None, :], atol=1e-6)
    # no crease: the smooth normals, which for angle weighting are the corner diagonals
    smooth = clnormals.soup_normals(triangles, weighting="angle", backend=backend)
    assert np.allclose(smooth, np.sign(triangles) / np.sqrt(3), atol=1e-6)


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
def test_cube_with_symmetric_triangulation_gives_diagonals_for_uniform_weighting(backend):
    # each side split into four triangles around its centre: every cube
    # corner touches two triangles of each side, so even uniform weights are symmetric
    triangles = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, w = [(axis + 1) % 3, (axis + 2) % 3]
            square = []
            for a, b in [(-1, -1), (1, -1), (1, 1), (-1, 1)]:
                p = np.zeros(3)
                p[axis], p[u], p[w] = sign * 0.5, a * 0.5, b * 0.5
                square.append(p)
            centre = np.zeros(3)
            centre[axis] = sign * 0.5
            for k in range(4):
                tri = [centre, square[k], square[(k + 1) % 4]]
                if sign < 0:
                    tri = tri[::-1]
                triangles.append(tri)
    triangles = np.array(triangles, np.float32)
    outward = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    assert np.all(np.einsum("tj,tj->t", outward, triangles.mean(axis=1)) > 0)  # counter-clockwise from outside
    normals = clnormals.soup_normals(triangles, weighting="uniform", backend=backend)
    corner = np.all(np.abs(triangles) == 0.5, axis=2)
    assert corner.sum() == 48
    assert np.allclose(normals[corner], np.sign(triangles[corner]) / np.sqrt(3), atol=1e-6)


@pytest.mark.parametrize("rule", RULES)
def test_cylinder_soup_smooth_sides_sharp_caps(rule):
    cylinder = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=24)
    triangles = soup_of(cylinder)
    normals = clnormals.soup_normals(triangles, crease_angle=30.0, weighting="angle", rule=rule)
    cap = np.abs(cylinder.face_normals[:, 2]) > 0.99
    assert np.allclose(np.abs(normals[cap, :, 2]), 1.0, atol=1e-6)
    radial = triangles[~cap].astype(np.float64) * [1, 1, 0]
    radial /= np.linalg.norm(radial, axis=2, keepdims=True)
    assert angles_deg(normals[~cap].reshape(-1, 3), radial.reshape(-1, 3)).max() < 1e-4


@pytest.mark.parametrize("crease_angle", [None, 30.0])
@pytest.mark.parametrize("rule", RULES)
def test_stl_round_trip_gives_the_indexed_mesh_normals(rule, crease_angle):
    mesh = trimesh.creation.capsule(height=1.0, radius=0.5, count=[16, 16])
    mesh = trimesh.Trimesh(mesh.vertices.astype(np.float32), mesh.faces, process=False)
    data = mesh.export(file_type="stl")
    soup = trimesh.load(io.BytesIO(data), file_type="stl", process=False)
    assert len(soup.vertices) == 3 * len(soup.faces)  # un-indexed: a soup
    soup_result = clnormals.soup_normals(soup.triangles, crease_angle=crease_angle, rule=rule)
    vertices = mesh.vertices.astype(np.float32)
    if crease_angle is None:
        indexed = clnormals.vertex_normals(vertices, mesh.faces)[mesh.faces]
    else:
        indexed = clnormals.corner_normals(vertices, mesh.faces, crease_angle=crease_angle, rule=rule)
    assert angles_deg(soup_result.reshape(-1, 3), indexed.reshape(-1, 3)).max() < 1e-4


def test_soup_shapes_and_the_callers_array():
    triangles = soup_of(trimesh.creation.icosphere(2))
    copy = triangles.copy()
    nested = clnormals.soup_normals(triangles, crease_angle=40.0)
    flat = clnormals.soup_normals(triangles.reshape(-1, 3), crease_angle=40.0)
    assert nested.shape == triangles.shape and flat.shape == (3 * len(triangles), 3)
    assert np.array_equal(nested.reshape(-1, 3), flat)
    assert np.array_equal(triangles, copy)  # welding is virtual


@pytest.mark.parametrize(
    ("triangles", "kwargs", "error", "message"),
    [
        (np.zeros((4, 3)), {}, ValueError, r"shape \(T, 3, 3\) or \(3T, 3\)"),
        (np.zeros((2, 3, 2)), {}, ValueError, r"shape \(T, 3, 3\) or \(3T, 3\)"),
        (np.zeros((1, 3, 3)), {"rule": "star"}, ValueError, "rule must be one of"),
        (np.zeros((1, 3, 3)), {"crease_angle": 200}, ValueError, "crease_angle must be in"),
        (np.zeros((1, 3, 3)), {"tolerance": -0.1}, ValueError, "tolerance must be >= 0"),
        (np.full((1, 3, 3), np.inf), {}, ValueError, "triangles must be finite"),
    ],
)
def test_soup_refuses_bad_input(triangles, kwargs, error, message):
    with pytest.raises(error, match=message):
        clnormals.soup_normals(triangles, **kwargs)


@st.composite
def lattice_soups(draw):
    """Random soups on an exact lattice, with degenerate triangles (repeated
    or collinear points) and duplicated triangles."""
    n_points = draw(st.integers(1, 12))
    points = draw(hnp.arrays(np.float32, (n_points, 3), elements=st.integers(-3, 3).map(float)))
    corners = draw(hnp.arrays(np.int64, (draw(st.integers(1, 30)), 3), elements=st.integers(0, n_points - 1)))
    if draw(st.booleans()):
        corners = np.vstack([corners, corners[: draw(st.integers(1, len(corners)))]])  # duplicates
    return points[corners]


@settings(max_examples=120, deadline=None)
@given(
    triangles=lattice_soups(),
    crease_angle=st.sampled_from([None, 0.0, 33.3, 97.1, 143.9]),  # no exact lattice ties (see test_corner_normals)
    weighting=st.sampled_from(clnormals.WEIGHTINGS),
    rule=st.sampled_from(RULES),
)
def test_random_soups_match_reference(triangles, crease_angle, weighting, rule):
    normals = clnormals.soup_normals(triangles, crease_angle=crease_angle, weighting=weighting, rule=rule)
    assert normals.shape == triangles.shape
    assert_unit_or_zero(normals.reshape(-1, 3))
    points, index = clnormals.weld(triangles.reshape(-1, 3))
    faces = index.reshape(-1, 3)
    if crease_angle is None:
        expected = specification.vertex_normals(points.astype(np.float64), faces, weighting)[faces]
        good = metrics.condition_numbers(points.astype(np.float64), faces, weighting)[faces] <= 100
        assert angles_deg(normals[good], expected[good]).max(initial=0.0) <= 0.01
        # zero exactly where no face contributes (an exact cancellation, kappa = inf, may give any unit row)
        _, magnitudes = specification.vertex_normal_sums(points.astype(np.float64), faces, weighting)
        assert np.all(normals[magnitudes[faces] == 0] == 0)
    else:
        assert_corners_match_reference(normals, points, faces, crease_angle, weighting, rule, max_ambiguous=0.3)
    if crease_angle is not None and rule == "cone" and weighting == "area":
        # the seed's literal scan, where no decision is a float64 tie
        seed = oracles.seed_soup_normals(triangles, crease_angle)
        details = specification.corner_normal_details(points.astype(np.float64), faces, crease_angle)
        good = (details["margin"] > 1e-9) & (details["kappa"] <= 100)
        assert angles_deg(normals[good], seed[good]).max(initial=0.0) <= 0.01


# -- split_vertices -------------------------------------------------------------------------


@pytest.mark.parametrize("rule", RULES)
def test_split_vertices_carries_the_corner_normals_exactly(rule):
    vertices, faces = procedural_mesh(2000, seed=8)
    corners = clnormals.corner_normals(vertices, faces, crease_angle=15.0, rule=rule)
    new_vertices, new_normals, new_faces, source = clnormals.split_vertices(vertices, faces, corners)
    assert np.array_equal(new_normals[new_faces], corners)
    assert np.array_equal(new_vertices[new_faces], vertices[faces])
    assert np.array_equal(new_vertices, vertices[source]) and new_vertices.dtype == vertices.dtype
    # the fewest: one per distinct (vertex, normal) pair
    pairs = np.column_stack([faces.ravel(), corners.reshape(-1, 3).view(np.uint32)])
    assert len(new_vertices) == len(np.unique(pairs, axis=0))
    assert np.all(np.diff(source) >= 0)


def test_split_vertices_of_a_cube_and_a_smooth_sphere():
    box = trimesh.creation.box()
    corners = clnormals.corner_normals(box.vertices, box.faces, crease_angle=30.0)
    new_vertices, _, _, source = clnormals.split_vertices(box.vertices, box.faces, corners)
    assert len(new_vertices) == 24 and np.bincount(source).tolist() == [3] * 8
    sphere = trimesh.creation.icosphere(3)
    corners = clnormals.corner_normals(sphere.vertices, sphere.faces, crease_angle=30.0)
    new_vertices, _, new_faces, source = clnormals.split_vertices(sphere.vertices, sphere.faces, corners)
    assert np.array_equal(source, np.arange(len(sphere.vertices)))  # nothing to split
    assert np.array_equal(new_faces, sphere.faces)


def test_split_vertices_treats_signed_zeros_as_equal_and_refuses_bad_shapes():
    vertices = np.eye(3)
    normals = np.array([[[0.0, 0.0, 1.0], [-0.0, 0.0, 1.0], [0.0, -0.0, 1.0]]], np.float32)
    new_vertices, new_normals, _, _ = clnormals.split_vertices(vertices, [[0, 1, 2]], normals)
    assert len(new_vertices) == 3 and not np.signbit(new_normals).any()
    with pytest.raises(ValueError, match="corner_normals must have shape"):
        clnormals.split_vertices(vertices, [[0, 1, 2]], normals[0])


def test_soup_with_tolerance_welds_jittered_copies():
    # a sphere soup whose copies of each point are jittered by ~1e-6 of its size:
    # exact welding keeps every triangle apart (flat shading), a tolerance joins them
    sphere = trimesh.creation.icosphere(3)
    triangles = soup_of(sphere).astype(np.float64)
    jittered = triangles + 1e-6 * np.random.default_rng(3).standard_normal(triangles.shape)
    flat = clnormals.soup_normals(jittered)
    assert angles_deg(flat.reshape(-1, 3), np.repeat(sphere.face_normals, 3, axis=0)).max() < 0.01
    smooth = clnormals.soup_normals(jittered, tolerance=1e-5)
    expected = clnormals.vertex_normals(sphere.vertices, sphere.faces)[sphere.faces]
    assert angles_deg(smooth.reshape(-1, 3), expected.reshape(-1, 3)).max() < 0.01
