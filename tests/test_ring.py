"""The one-ring layout (ring_build) and its kernels (method="ring"): the fan
order of each ring, the vertices it lists instead, and their normals against
the float64 reference (outputs poisoned).  The layouts-wide tests of
test_vertex_normals run the method on every mesh as well."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest
import trimesh

import clnormals
from clnormals.backends.opencl import ring
from clnormals.backends.opencl.device_topology import constants_of

from .helpers import assert_matches_reference, procedural_mesh

SLOTS = ring.RING_SLOTS


def ring_of(topology, queue):
    """((SLOTS, V) int32 ring, listed internal ids) of ``topology``."""
    layout = constants_of(topology, queue.context).ring(queue)
    slots = np.empty((SLOTS, topology.n_vertices), np.int32)
    cl.enqueue_copy(queue, slots, layout.ring).wait()
    listed = np.empty(layout.n_listed, np.int32)
    if layout.n_listed:
        cl.enqueue_copy(queue, listed, layout.listed).wait()
    return slots, listed


def fan(n_faces: int, closed: bool, height: float = 0.3):
    """A vertex 0 at the apex of ``n_faces`` triangles (0, i, i + 1) around
    it, counter-clockwise seen from above; the last closes on the first."""
    angles = np.linspace(0, 2 * np.pi, n_faces, endpoint=False) if closed else np.linspace(0, 1.5 * np.pi, n_faces + 1)
    rim = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    vertices = np.vstack([[0, 0, height], rim]).astype(np.float32)
    n_rim = len(rim)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n_rim] for i in range(n_faces)], np.int32)
    return vertices, faces


def test_a_closed_fan_in_order_from_its_first_corner(queue):
    vertices, faces = fan(6, closed=True)
    faces = faces[[3, 1, 4, 0, 5, 2]]  # the fan order is not the faces' order
    slots, listed = ring_of(clnormals.Topology(faces, len(vertices)), queue)
    # v 0's first corner in CSR order is face 0's, (0, 4, 5); the fan turns on 5, 6, 1, ...
    assert slots[:, 0].tolist() == [4, 5, 6, 1, 2, 3, 4, 0]
    assert listed.size == 0
    # a rim vertex, on two faces of an open fan: from the face nothing precedes
    assert slots[:, 1].tolist() == [2, 0, 6, 1, 1, 1, 1, 1]


def test_an_open_fan_starts_where_nothing_precedes(queue):
    vertices, faces = fan(5, closed=False)
    slots, listed = ring_of(clnormals.Topology(faces[::-1].copy(), len(vertices)), queue)
    assert slots[:, 0].tolist() == [1, 2, 3, 4, 5, 6, 0, 0]
    assert listed.size == 0


@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
def test_listed_vertices(weighting, queue):
    """Each vertex the ring cannot hold is listed, and all agree with the reference."""
    pieces = []
    # more faces than the slots hold: SLOTS faces around one apex
    pieces.append(fan(SLOTS, closed=True))
    # two fans at one vertex (two cones sharing their apex, 6 faces in all)
    up, down = fan(3, closed=True, height=0.4), fan(3, closed=True, height=-0.4)
    down_vertices = down[0].copy()
    down_vertices[1:, :2] *= 0.5
    pieces.append((np.vstack([up[0], down_vertices[1:]]), np.vstack([up[1], np.where(down[1] > 0, down[1] + 3, 0)])))
    # a winding flipped in a closed fan: two faces with the same neighbour ahead
    flipped_vertices, flipped = fan(6, closed=True)
    flipped[2] = flipped[2][[0, 2, 1]]
    pieces.append((flipped_vertices, flipped))
    # a face that repeats its apex, beside a good fan
    repeated_vertices, repeated = fan(4, closed=False)
    pieces.append((repeated_vertices, np.vstack([repeated, [[0, 0, 2]]])))
    for vertices, faces in pieces:
        topology = clnormals.Topology(faces, len(vertices))
        _, listed = ring_of(topology, queue)
        assert 0 in listed.tolist()
        normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, method="ring", queue=queue)
        assert_matches_reference(normals, vertices, faces, weighting)


def test_boundary_and_isolated_vertices(queue):
    grid = trimesh.creation.box().subdivide().subdivide()
    keep = grid.faces[grid.triangles_center[:, 2] < 0.4]  # open at the top: boundary fans
    vertices = np.vstack([grid.vertices, [[5, 5, 5]]]).astype(np.float32)  # and one vertex on no face
    topology = clnormals.Topology(keep, len(vertices))
    slots, listed = ring_of(topology, queue)
    assert listed.size == 0
    assert np.all(slots[:, -1] == len(vertices) - 1)
    normals = clnormals.vertex_normals(vertices, topology, weighting="angle", method="ring", queue=queue)
    assert_matches_reference(normals, vertices, keep, "angle")
    assert np.array_equal(normals[-1], np.zeros(3, np.float32))


def test_ring_entries_are_each_vertex_fan(queue):
    """Every face of an unlisted vertex is one consecutive pair of its ring,
    in its own winding, and the pads add nothing."""
    vertices, faces = procedural_mesh(3000, seed=21)
    topology = clnormals.Topology(faces, len(vertices))
    slots, listed = ring_of(topology, queue)
    unlisted = np.setdiff1d(np.arange(len(vertices)), listed)
    for v in unlisted[:: max(1, len(unlisted) // 400)]:
        at_v = faces[(faces == v).any(axis=1)]
        rotated = {tuple(np.roll(face, -int(np.flatnonzero(face == v)[0]))[1:]) for face in at_v}
        pairs = [(a, b) for a, b in zip(slots[:-1, v], slots[1:, v], strict=True) if a != v and b != v]
        assert sorted(pairs) == sorted(rotated)
        assert len(pairs) == len(at_v)


def test_same_input_same_bits_and_one_build(queue):
    vertices, faces = procedural_mesh(20000, seed=22)
    topology = clnormals.Topology(faces, len(vertices))
    first = clnormals.vertex_normals(vertices, topology, method="ring", queue=queue)
    layout = constants_of(topology, queue.context).ring(queue)
    second = clnormals.vertex_normals(vertices, topology, method="ring", queue=queue)
    assert np.array_equal(first, second)
    assert constants_of(topology, queue.context).ring(queue) is layout


@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
def test_the_fullest_ring_it_holds(weighting, queue):
    vertices, faces = fan(SLOTS - 1, closed=True)  # SLOTS neighbours, the last the first again
    topology = clnormals.Topology(faces, len(vertices))
    slots, listed = ring_of(topology, queue)
    assert listed.size == 0 and slots[0, 0] == slots[-1, 0]
    normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, method="ring", queue=queue)
    assert_matches_reference(normals, vertices, faces, weighting)


def grid_mesh(n: int):
    """An n x n grid of vertices in row order (neighbours' ids near each
    other), two triangles a cell."""
    y, x = np.mgrid[0:n, 0:n].astype(np.float32)
    vertices = np.stack([x.ravel(), y.ravel(), 0.1 * np.sin(0.3 * x.ravel()) * np.cos(0.2 * y.ravel())], axis=1)
    index = np.arange(n * n).reshape(n, n)
    quads = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], axis=-1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)
    return np.ascontiguousarray(vertices, np.float32), faces


class _Device:
    """What measured_fast_on reads of a device."""

    def __init__(self, version: str, kind=cl.device_type.CPU):
        self.type = kind
        name = "NVIDIA CUDA" if "CUDA" in version else "Portable Computing Language"
        self.platform = type("Platform", (), {"name": name, "version": version})()


PYPI_POCL = "OpenCL 3.0 PoCL 3.0-rc2  Linux, Release, RELOC, LLVM 14.0.6, SLEEF, DISTRO, POCL_DEBUG"
DEBIAN_POCL = "OpenCL 3.0 PoCL 3.1+debian  Linux, None+Asserts, RELOC, SPIR, LLVM 15.0.6, SLEEF, DISTRO, POCL_DEBUG"


def test_the_devices_the_ring_was_measured_fast_on():
    assert ring.measured_fast_on(_Device(PYPI_POCL))
    assert ring.measured_fast_on(_Device(DEBIAN_POCL))
    assert not ring.measured_fast_on(_Device(DEBIAN_POCL.replace("LLVM 15.0.6", "LLVM 16.0.6")))
    assert not ring.measured_fast_on(_Device(PYPI_POCL, cl.device_type.GPU))
    assert not ring.measured_fast_on(_Device("OpenCL 3.0 CUDA 12.4.131"))


def test_auto_prefers_the_ring_for_large_meshes_of_near_ids():
    fast, slow = _Device(PYPI_POCL), _Device(PYPI_POCL, cl.device_type.GPU)
    vertices, faces = grid_mesh(520)  # 270,400 vertices
    topology = clnormals.Topology(faces, len(vertices))
    assert [ring.prefers_ring(topology, w, fast) for w in clnormals.WEIGHTINGS] == [
        w in ("uniform", "area") for w in clnormals.WEIGHTINGS
    ]
    assert not ring.prefers_ring(topology, "area", slow)
    assert not ring.prefers_ring(clnormals.Topology(faces, len(vertices), reorder="rcm"), "area", fast)
    shuffle = np.random.default_rng(3).permutation(len(vertices))
    assert not ring.prefers_ring(clnormals.Topology(shuffle[faces], len(vertices)), "area", fast)
    small_vertices, small_faces = grid_mesh(300)  # 90,000 vertices
    assert not ring.prefers_ring(clnormals.Topology(small_faces, len(small_vertices)), "area", fast)


@pytest.mark.parametrize("weighting", ["area", "uniform"])
def test_auto_on_the_ring_gives_its_bits_in_calls_and_pipelines(weighting, queue, monkeypatch):
    monkeypatch.setattr(ring, "AUTO_MIN_VERTICES", 1000)  # the rule, scaled to a small grid (rows 60 ids apart)
    monkeypatch.setattr(ring, "AUTO_FAR_IDS", 256)
    monkeypatch.setattr(ring, "measured_fast_on", lambda device: True)  # whatever device runs the tests
    vertices, faces = grid_mesh(60)
    topology = clnormals.Topology(faces, len(vertices))
    expected = clnormals.vertex_normals(vertices, topology, weighting=weighting, method="ring", queue=queue)
    assert_matches_reference(expected, vertices, faces, weighting)
    clnormals.vertex_normals(vertices, topology, weighting=weighting, method="clusters", queue=queue)  # a layout built
    for _ in range(3):  # and not taken by "auto", whose positions the cluster kernel would check
        auto = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)
        assert np.array_equal(auto, expected)
    with clnormals.NormalsPipeline(topology, weighting=weighting, queue=queue) as pipe:
        assert pipe.method == "ring"
        assert np.array_equal(pipe.compute(vertices), expected)
    shuffle = np.random.default_rng(4).permutation(len(vertices))
    scattered = clnormals.Topology(shuffle[faces], len(vertices))
    assert clnormals.NormalsPipeline(scattered, weighting=weighting, queue=queue).method == "clusters"
    assert clnormals.NormalsPipeline(topology, weighting="angle", queue=queue).method == "clusters"
    clusters_bits = clnormals.vertex_normals(vertices, topology, weighting="angle", method="clusters", queue=queue)
    assert np.array_equal(clnormals.vertex_normals(vertices, topology, weighting="angle", queue=queue), clusters_bits)


def test_auto_keeps_the_cluster_layout_on_other_devices(queue, monkeypatch):
    monkeypatch.setattr(ring, "AUTO_MIN_VERTICES", 1000)
    monkeypatch.setattr(ring, "AUTO_FAR_IDS", 256)
    monkeypatch.setattr(ring, "measured_fast_on", lambda device: False)
    vertices, faces = grid_mesh(60)
    topology = clnormals.Topology(faces, len(vertices))
    expected = clnormals.vertex_normals(vertices, topology, method="clusters", queue=queue)
    for _ in range(3):
        assert np.array_equal(clnormals.vertex_normals(vertices, topology, queue=queue), expected)
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        assert pipe.method == "clusters"
        assert np.array_equal(pipe.compute(vertices), expected)
