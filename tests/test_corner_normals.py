"""Crease-aware corner normals: analytic truths (cube, cylinder), the cone and
fan rules against the float64 reference and against literal oracles, and
OpenCL against the reference on random, procedural and real meshes (outputs
poisoned)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import clnormals
from clnormals.backends import numpy as specification

from . import oracles
from .helpers import (
    REAL_MESHES,
    angles_deg,
    assert_corners_match_reference,
    load_real_mesh,
    procedural_mesh,
    random_meshes,
)

RULES = clnormals.RULES
WEIGHTINGS = clnormals.WEIGHTINGS


def opencl_corners(vertices, faces, crease_angle, weighting="area", rule="cone", reorder=None, queue=None):
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    return clnormals.corner_normals(
        vertices, topology, crease_angle=crease_angle, weighting=weighting, rule=rule, queue=queue
    )


# -- analytic truths -----------------------------------------------------------


@pytest.mark.parametrize("reorder", [None, "rcm"])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
@pytest.mark.parametrize("rule", RULES)
def test_cube_corners_keep_their_face_normals(rule, weighting, reorder, queue):
    box = trimesh.creation.box()
    normals = opencl_corners(box.vertices.astype(np.float32), box.faces, 30.0, weighting, rule, reorder, queue)
    face_normals = box.face_normals.astype(np.float32)
    assert np.allclose(normals, face_normals[:, None, :], atol=1e-6)


@pytest.mark.parametrize("rule", RULES)
def test_no_crease_cube_gives_the_corner_diagonals(rule, queue):
    # 180 degrees smooths every pair (no two face normals of a cube are
    # opposite at a corner): each corner takes the smooth vertex normal
    box = trimesh.creation.box()
    vertices = box.vertices.astype(np.float32)
    normals = opencl_corners(vertices, box.faces, 180.0, "angle", rule, None, queue)
    diagonal = np.sign(vertices) / np.sqrt(3)
    assert np.allclose(normals, diagonal[box.faces], atol=1e-6)


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_cylinder_sides_smooth_caps_sharp(rule, reorder, queue):
    cylinder = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=32)
    vertices = cylinder.vertices.astype(np.float32)
    normals = opencl_corners(vertices, cylinder.faces, 30.0, "angle", rule, reorder, queue)
    face_normals = cylinder.face_normals
    cap = np.abs(face_normals[:, 2]) > 0.99
    # cap corners: the cap's normal; side corners: the radial direction (each
    # planar side quad adds 90 degrees of angle at each of its corners)
    assert np.allclose(normals[cap], np.sign(face_normals[cap, 2])[:, None, None] * [0, 0, 1], atol=1e-6)
    side_points = vertices[cylinder.faces[~cap]].astype(np.float64)
    radial = side_points * [1, 1, 0]
    radial /= np.linalg.norm(radial, axis=2, keepdims=True)
    assert angles_deg(normals[~cap].reshape(-1, 3), radial.reshape(-1, 3)).max() < 1e-4


def fold_around_a_vertex():
    """Faces around vertex 0 (a boundary vertex, an open fan) in ring order
    A, B, C, D: B and C are folded steeply, so the edges A|B and C|D are
    sharp at 30 degrees, while D is within 30 degrees of A."""
    angles = np.radians([0, 40, 80, 120, 160])
    heights = [0.0, 0.0, 0.9, 0.0, 0.25]
    ring = np.column_stack([np.cos(angles), np.sin(angles), heights])
    vertices = np.vstack([[0, 0, 0], ring]).astype(np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]])
    return vertices, faces


def test_cone_and_fan_differ_where_a_sharp_edge_separates_close_faces(queue):
    vertices, faces = fold_around_a_vertex()
    n, _ = specification.face_normals(vertices.astype(np.float64), faces)
    angle = lambda f, g: angles_deg(n[[f]], n[[g]])[0]  # noqa: E731
    assert angle(0, 1) > 30 and angle(2, 3) > 30 and angle(0, 3) < 30  # the premise
    cone = opencl_corners(vertices, faces, 30.0, "area", "cone", None, queue)
    fan = opencl_corners(vertices, faces, 30.0, "area", "fan", None, queue)
    # corner 0 of face A: the cone adds D (close to A) across the fold; the fan cannot reach it
    assert angles_deg(fan[[0], 0], n[[0]])[0] < 1e-5
    assert angles_deg(cone[[0], 0], n[[0]])[0] > 1.0
    assert_corners_match_reference(cone, vertices, faces, 30.0, "area", "cone")
    assert_corners_match_reference(fan, vertices, faces, 30.0, "area", "fan")


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_zero_area_corner_takes_the_smooth_vertex_normal(rule, weighting, queue):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 0, 0]], np.float32)
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 1, 4], [2, 2, 3]])  # a flat face, a wall, collinear, repeated
    normals = opencl_corners(vertices, faces, 30.0, weighting, rule, None, queue)
    smooth = specification.vertex_normals(vertices.astype(np.float64), faces, weighting)
    for f in (2, 3):
        assert angles_deg(normals[f], smooth[faces[f]]).max() < 1e-5
        assert np.array_equal(np.any(normals[f] != 0, axis=1), np.any(smooth[faces[f]] != 0, axis=1))
    assert_corners_match_reference(normals, vertices, faces, 30.0, weighting, rule)


@pytest.mark.parametrize("rule", RULES)
def test_zero_crease_angle_gives_face_normals(rule, queue):
    vertices, faces = procedural_mesh(2000, seed=3)
    normals = opencl_corners(vertices, faces, 0.0, "area", rule, None, queue)
    face_normals, _ = specification.face_normals(vertices.astype(np.float64), faces)
    assert angles_deg(normals.reshape(-1, 3), np.repeat(face_normals, 3, axis=0)).max() < 1e-3


@pytest.mark.parametrize("rule", RULES)
def test_full_crease_angle_gives_vertex_normals(rule, queue):
    vertices, faces = procedural_mesh(5120, seed=4)  # a whole noisy sphere: closed, so every fan is a ring
    normals = opencl_corners(vertices, faces, 180.0, "area", rule, None, queue)
    smooth = specification.vertex_normals(vertices.astype(np.float64), faces, "area")
    assert angles_deg(normals.reshape(-1, 3), smooth[faces].reshape(-1, 3)).max() < 1e-3


# -- the rules against literal oracles ----------------------------------------------


def brute_force_fan(vertices, faces, crease_angle, weighting):
    """The fan rule by a literal walk: for each corner, grow its set of faces
    around the vertex by crossing shared edges that join exactly two faces of
    opposite winding whose normals are within the angle.  Pure Python."""
    normals, _ = specification.face_normals(vertices, faces)
    weights = specification.corner_weights(vertices, faces, weighting)
    smooth = specification.vertex_normals(vertices, faces, weighting)
    threshold = np.cos(np.radians(crease_angle))
    faces = [tuple(int(i) for i in face) for face in faces]
    directed = {}
    for f, face in enumerate(faces):
        for k in range(3):
            directed.setdefault(frozenset((face[k], face[(k + 1) % 3])), []).append((f, face[k], face[(k + 1) % 3]))
    result = np.zeros((len(faces), 3, 3))
    for f, face in enumerate(faces):
        for k, v in enumerate(face):
            if not np.any(normals[f]):
                result[f, k] = smooth[v]
                continue
            fan, frontier = {(f, k)}, [(f, k)]
            while frontier:
                g, corner = frontier.pop()
                for other in (faces[g][(corner + 1) % 3], faces[g][(corner + 2) % 3]):
                    sides = directed[frozenset((v, other))]
                    if len(sides) != 2 or sides[0][1] != sides[1][2] or sides[0][1] == sides[0][2]:
                        continue
                    if g not in (sides[0][0], sides[1][0]):
                        continue
                    h = sides[1][0] if sides[0][0] == g else sides[0][0]
                    if not normals[g] @ normals[h] > threshold:
                        continue
                    for m in range(3):
                        if faces[h][m] == v and (h, m) not in fan:
                            fan.add((h, m))
                            frontier.append((h, m))
            total = sum(weights[g, m] * normals[g] for g, m in fan)
            length = np.linalg.norm(total)
            result[f, k] = total / length if length > 0 else 0.0
    return result


@pytest.mark.parametrize("weighting", WEIGHTINGS)
@pytest.mark.parametrize("crease_angle", [10.0, 30.0, 120.0])
def test_reference_fan_equals_a_literal_walk(weighting, crease_angle):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    rng = np.random.default_rng(5)
    vertices = sphere.vertices * (1 + 0.3 * rng.random((len(sphere.vertices), 1)))
    faces = np.vstack([sphere.faces[:-6], [[0, 0, 1], [2, 3, 4]]])  # holes, a degenerate face, a duplicate
    expected = brute_force_fan(vertices, faces, crease_angle, weighting)
    actual = specification.corner_normals(vertices, faces, crease_angle, weighting, "fan")
    assert np.allclose(actual, expected, atol=1e-12)


@pytest.mark.parametrize("crease_angle", [0.0, 25.0, 60.0, 180.0])
def test_reference_cone_equals_the_seed_scan_on_soups(crease_angle):
    for mesh in (trimesh.creation.box(), trimesh.creation.cylinder(1.0, 2.0, sections=9), trimesh.creation.cone(1, 1)):
        triangles = mesh.vertices[mesh.faces].astype(np.float32).astype(np.float64)
        points, index = clnormals.weld(triangles.reshape(-1, 3))
        faces = index.reshape(-1, 3)
        expected = oracles.seed_soup_normals(triangles, crease_angle)
        actual = specification.corner_normals(points.astype(np.float64), faces, crease_angle, "area", "cone")
        assert np.allclose(actual, expected, atol=1e-12)


# -- OpenCL against the reference ---------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    mesh=random_meshes(),
    # not 90 or 180 degrees: lattice faces are often exactly perpendicular or
    # opposite, true ties that float32 may decide either way
    crease_angle=st.sampled_from([0.0, 17.3, 33.3, 61.7, 97.1, 143.9]),
    weighting=st.sampled_from(WEIGHTINGS),
    rule=st.sampled_from(RULES),
    reorder=st.sampled_from([None, "rcm"]),
)
def test_random_meshes_match_reference(mesh, crease_angle, weighting, rule, reorder):
    vertices, faces = mesh
    normals = opencl_corners(vertices, faces, crease_angle, weighting, rule, reorder)
    # tiny random meshes have few corners: allow the (rare) ambiguous ones a larger share
    assert_corners_match_reference(normals, vertices, faces, crease_angle, weighting, rule, max_ambiguous=0.2)


@pytest.mark.parametrize("n_faces", [1, 2, 13, 511, 100003])
@pytest.mark.parametrize("rule", RULES)
def test_procedural_meshes_of_odd_sizes(n_faces, rule, queue):
    vertices, faces = procedural_mesh(n_faces, seed=n_faces)
    normals = opencl_corners(vertices, faces, 10.0, "area", rule, None, queue)
    assert_corners_match_reference(normals, vertices, faces, 10.0, "area", rule)


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_high_valence_vertices(rule, weighting, queue):
    # cone apex and cap centres have tens of corners: the loop kernel's vertices
    mesh = trimesh.util.concatenate(
        [trimesh.creation.cone(1.0, 1.0, sections=40), trimesh.creation.cylinder(1.0, 1.0, sections=7)]
    )
    vertices = mesh.vertices.astype(np.float32)
    topology = clnormals.Topology(mesh.faces, len(vertices))
    assert len(topology.overflow_vertices) >= 3
    normals = clnormals.corner_normals(vertices, topology, crease_angle=40.0, weighting=weighting, rule=rule)
    assert_corners_match_reference(normals, vertices, mesh.faces, 40.0, weighting, rule)


def bowtie_beside_a_cone():
    """A cone (its apex and its base's centre: 40 corners, each one fan)
    beside a bowtie: two fans of five triangles that share only their centre
    (10 corners, two fans), in planes 20 degrees apart."""
    angles = np.concatenate([np.linspace(0.1, np.pi - 0.1, 6), np.linspace(np.pi + 0.1, 2 * np.pi - 0.1, 6)])
    ring = np.stack([np.cos(angles), np.sin(angles), 0.18 * np.abs(np.sin(angles))], axis=1)
    bowtie = np.vstack([np.zeros(3), ring])
    fans = [(0, 1 + i, 2 + i) for i in range(5)] + [(0, 7 + i, 8 + i) for i in range(5)]
    cone = trimesh.creation.cone(1.0, 1.0, sections=40)
    vertices = np.vstack([bowtie, cone.vertices + np.array([3.0, 0.0, 0.0])]).astype(np.float32)
    faces = np.vstack([np.array(fans), cone.faces + len(bowtie)]).astype(np.int32)
    return vertices, faces


def one_fan_by_connectivity(topology: clnormals.Topology, vertex: int) -> bool:
    """Whether the corners at ``vertex`` form one component of the graph
    whose edges join each corner c to corner_links[c] (an oracle that walks
    nothing in order)."""
    offsets, corners, links = topology.csr_offsets, topology.csr_corners, topology.corner_links
    own = corners[offsets[vertex] : offsets[vertex + 1]]
    neighbours = {c: set() for c in own.tolist()}
    for c in own.tolist():
        if links[c] >= 0:
            neighbours[c].add(int(links[c]))
            neighbours[int(links[c])].add(c)
    seen, todo = set(), [int(own[0])]
    while todo:
        c = todo.pop()
        if c not in seen:
            seen.add(c)
            todo.extend(neighbours[c] - seen)
    return len(seen) == len(own)


def test_one_fan_bits_of_the_listed_vertices_are_made_once_and_right(queue):
    """The fan rule's loop kernel skips a listed vertex whose faces all lie
    near m when its corners form one fan, from bits made once per Topology
    and context (listed_one_fan): they agree with a connectivity oracle (a
    cone's apex and base centre: one fan; a bowtie's centre: two), a second
    call makes them again nowhere, and the bowtie's corners take their own
    fan's normal, 10 degrees from m, as the reference does."""
    import pyopencl as cl

    from clnormals.backends.opencl.device_topology import constants_of

    vertices, faces = bowtie_beside_a_cone()
    topology = clnormals.Topology(faces, len(vertices))
    listed = topology.overflow_vertices
    assert 0 in listed.tolist() and len(listed) == 3
    expected = np.array([one_fan_by_connectivity(topology, v) for v in listed.tolist()])
    assert expected.tolist().count(False) == 1  # the bowtie's centre
    for _ in range(3):  # the first call builds no cluster layout, the second one does
        normals = clnormals.corner_normals(vertices, topology, crease_angle=60.0, rule="fan", queue=queue)
        assert_corners_match_reference(normals, vertices, faces, 60.0, "area", "fan")
    buffer = constants_of(topology, queue.context).derived("listed_one_fan", lambda: pytest.fail("made again"))
    bits = np.empty(len(listed), np.uint8)
    cl.enqueue_copy(queue, bits, buffer)
    assert np.array_equal(bits != 0, expected) and set(bits.tolist()) <= {0, 1}
    centre = faces[:10] == 0
    smooth = clnormals.vertex_normals(vertices, topology, queue=queue)[0]
    assert np.all(angles_deg(normals[:10][centre], smooth[None, :]) > 9.0)


@pytest.mark.parametrize("reorder", [None, "rcm"])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("name", REAL_MESHES or ["(none)"])
def test_real_meshes_match_reference(name, rule, weighting, reorder, queue):
    mesh = load_real_mesh(name)
    vertices = np.asarray(mesh.vertices, np.float32)
    normals = opencl_corners(vertices, mesh.faces, 30.0, weighting, rule, reorder, queue)
    assert_corners_match_reference(normals, vertices, mesh.faces, 30.0, weighting, rule)


@pytest.mark.parametrize("rule", RULES)
def test_fandisk_sharp_corner_count_is_the_same_on_both_backends(rule, queue):
    mesh = load_real_mesh("fandisk.obj")
    vertices = np.asarray(mesh.vertices, np.float32)
    smooth = clnormals.vertex_normals(vertices, mesh.faces, backend="numpy")[mesh.faces].reshape(-1, 3)
    counts = {}
    for backend in clnormals.BACKENDS:
        corners = clnormals.corner_normals(vertices, mesh.faces, crease_angle=30.0, rule=rule, backend=backend)
        counts[backend] = int(np.sum(angles_deg(corners.reshape(-1, 3), smooth) > 0.5))
    assert counts["opencl"] == counts["numpy"] > 1000  # fandisk's creases make thousands of split corners


# -- invariants, determinism, API -------------------------------------------------------


@pytest.mark.parametrize("rule", RULES)
def test_sorted_faces_with_an_unchanged_vertex_order(rule, queue):
    # reorder="rcm" may keep the vertex order yet sort the faces: corner rows
    # must still land in the caller's face order (found by hypothesis)
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    faces = np.array([[2, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [0, 0, 1]])
    topology = clnormals.Topology(faces, 3, reorder="rcm")
    assert not topology.is_reordered and topology.faces_reordered  # the premise
    normals = clnormals.corner_normals(vertices, topology, crease_angle=0.0, rule=rule, queue=queue)
    assert_corners_match_reference(normals, vertices, faces, 0.0, "area", rule, max_ambiguous=1.0)
    expected = opencl_corners(vertices, faces, 0.0, "area", rule, None, queue)
    assert np.array_equal(normals, expected)


@pytest.mark.parametrize("rule", RULES)
def test_same_input_gives_the_same_bits(rule, queue):
    vertices, faces = procedural_mesh(20000, seed=9)
    topology = clnormals.Topology(faces, len(vertices))
    first = clnormals.corner_normals(vertices, topology, crease_angle=5.0, rule=rule, queue=queue)
    second = clnormals.corner_normals(vertices, topology, crease_angle=5.0, rule=rule, queue=queue)
    assert np.array_equal(first, second)


@pytest.mark.parametrize("reorder", [None, "rcm"])
@pytest.mark.parametrize("rule", RULES)
def test_every_crease_vertex_is_written_whatever_the_span(rule, reorder, queue, monkeypatch):
    """corner_normals_crease looks through CREASE_SPAN_CPU vertices a
    work-item on a CPU: spans that do and do not divide V (the last
    work-item's part short) write every crease vertex's rows, with the bits
    of one work-item per vertex."""
    from clnormals.backends.opencl import corner_normals as opencl_corner_normals

    vertices, faces = procedural_mesh(3001, seed=12)
    results = []
    for span in (1, 7, 64, 4096):
        monkeypatch.setattr(opencl_corner_normals, "CREASE_SPAN_CPU", span)
        normals = opencl_corners(vertices, faces, 20.0, "area", rule, reorder, queue)
        assert_corners_match_reference(normals, vertices, faces, 20.0, "area", rule)
        results.append(normals)
    assert all(np.array_equal(results[0], r) for r in results[1:])
    # the mesh has crease vertices at all: their corners differ from the smooth normal
    smooth = clnormals.vertex_normals(vertices, faces, queue=queue)[faces]
    assert np.mean(angles_deg(results[0].reshape(-1, 3), smooth.reshape(-1, 3)) > 1.0) > 0.01


@pytest.mark.parametrize("rule", RULES)
def test_every_row_is_scattered_whatever_the_rows_per_work_item(rule, queue, monkeypatch):
    """corner_normals_scatter writes 4 * SCATTER_QUADS_CPU rows a work-item
    on a CPU, with streaming stores: counts that leave the last work-item
    short, and with a tail of rows not a multiple of four, write every row
    (the output poisoned first), with the bits of four rows a work-item."""
    from clnormals.backends.opencl import buffers
    from clnormals.backends.opencl import corner_normals as opencl_corner_normals

    monkeypatch.setattr(buffers, "POISON", True)
    vertices, faces = procedural_mesh(3001, seed=12)
    n_rows = 3 * len(faces)
    if n_rows % 4 == 0:  # a tail of one to three rows past the last four
        faces = faces[:-1]
        n_rows -= 3
    results = []
    for quads in (1, 7, 1024):
        monkeypatch.setattr(opencl_corner_normals, "SCATTER_QUADS_CPU", quads)
        assert quads == 1 or n_rows % (4 * quads) != 0
        normals = opencl_corners(vertices, faces, 20.0, "area", rule, None, queue)
        assert np.isfinite(normals).all()
        assert_corners_match_reference(normals, vertices, faces, 20.0, "area", rule)
        results.append(normals)
    assert all(np.array_equal(results[0], r) for r in results[1:])


@pytest.mark.parametrize("rule", RULES)
def test_the_gpu_form_of_the_corner_kernels_gives_the_cpu_forms_bits(rule, queue, monkeypatch):
    """With the device taken for a GPU (no prefetch, plain stores, four
    rows and one crease vertex a work-item, the cluster kernels' form of one
    lane), corner normals on PoCL give the CPU form's bits and the
    reference's normals, at a Topology's first call (stage 1 from its CSR)
    and its second (from the cluster layout): the GPU form of
    corner_normals.cl built and run."""
    from clnormals.backends.opencl import buffers

    vertices, faces = procedural_mesh(3001, seed=12)

    def first_and_second_calls():
        topology = clnormals.Topology(faces, len(vertices))
        options = {"crease_angle": 20.0, "weighting": "angle", "rule": rule, "queue": queue}
        return [clnormals.corner_normals(vertices, topology, **options) for _ in range(2)]

    cpu_form = first_and_second_calls()
    monkeypatch.setattr(buffers, "is_cpu", lambda device: False)
    gpu_form = first_and_second_calls()
    for gpu, cpu in zip(gpu_form, cpu_form, strict=True):
        assert_corners_match_reference(gpu, vertices, faces, 20.0, "angle", rule)
        assert np.array_equal(gpu, cpu)


@pytest.mark.parametrize("rule", RULES)
def test_face_order_independence(rule, queue):
    vertices, faces = procedural_mesh(3000, seed=11)
    order = np.random.default_rng(2).permutation(len(faces))
    normals = opencl_corners(vertices, faces, 20.0, "angle", rule, None, queue)
    shuffled = opencl_corners(vertices, faces[order], 20.0, "angle", rule, None, queue)
    assert angles_deg(normals[order].reshape(-1, 3), shuffled.reshape(-1, 3)).max() < 1e-4


def test_out_argument_is_written_and_returned(queue):
    vertices, faces = procedural_mesh(500, seed=1)
    out = np.full((len(faces), 3, 3), np.nan, np.float32)
    for backend in clnormals.BACKENDS:
        result = clnormals.corner_normals(vertices, faces, backend=backend, out=out)
        assert result is out and np.isfinite(out).all()
        assert_corners_match_reference(out, vertices, faces, 30.0, "area", "cone")


@pytest.mark.parametrize("offset", [4, 8, 12])
@pytest.mark.parametrize("rule", RULES)
def test_out_off_the_vector_alignment_gets_the_same_bits(offset, rule, queue):
    """An out array a few bytes into a larger buffer (not 16-byte aligned:
    corner_normals_scatter stores float4 rows) is written through a copy,
    with the bits of an aligned one, on the first call and on the layout's;
    3F % 4 != 0, so the scatter's last rows are the one-by-one tail."""
    vertices, faces = procedural_mesh(8001, seed=21)
    assert 36 * len(faces) > 256 * 1024 and (3 * len(faces)) % 4
    topology = clnormals.Topology(faces, len(vertices))
    raw = np.zeros(36 * len(faces) + 64, np.uint8)
    start = -raw.ctypes.data % 16 + offset
    out = raw[start : start + 36 * len(faces)].view(np.float32).reshape(len(faces), 3, 3)
    assert out.ctypes.data % 16 == offset
    for _ in range(2):  # the second call runs stage 1 on the cluster layout
        out[...] = np.nan
        aligned = clnormals.corner_normals(vertices, topology, crease_angle=20.0, rule=rule, queue=queue)
        result = clnormals.corner_normals(vertices, topology, crease_angle=20.0, rule=rule, queue=queue, out=out)
        assert result is out and np.array_equal(out, aligned)
    assert_corners_match_reference(out, vertices, faces, 20.0, "area", rule)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"crease_angle": -1.0}, ValueError, "crease_angle must be in"),
        ({"crease_angle": 181.0}, ValueError, "crease_angle must be in"),
        ({"crease_angle": float("nan")}, ValueError, "crease_angle must be finite"),
        ({"crease_angle": True}, TypeError, "crease_angle must be a real number"),
        ({"crease_angle": "30"}, TypeError, "crease_angle must be a real number"),
        ({"rule": "star"}, ValueError, "rule must be one of"),
        ({"weighting": "mean"}, ValueError, "weighting must be one of"),
        ({"out": np.zeros((1, 3, 3), np.float64)}, TypeError, "out must have dtype float32"),
        ({"out": np.zeros((2, 3, 3), np.float32)}, ValueError, "out must have shape"),
        ({"out": np.zeros((1, 3, 3), np.float32, order="F")[:, ::-1]}, ValueError, "C-contiguous"),
    ],
)
def test_bad_arguments_are_refused(kwargs, error, message):
    vertices = np.eye(3, dtype=np.float32)
    with pytest.raises(error, match=message):
        clnormals.corner_normals(vertices, [[0, 1, 2]], **kwargs)


def test_empty_mesh(queue):
    for backend in clnormals.BACKENDS:
        normals = clnormals.corner_normals(np.zeros((0, 3)), np.zeros((0, 3), int), backend=backend)
        assert normals.shape == (0, 3, 3) and normals.dtype == np.float32
