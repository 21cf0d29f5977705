"""Topology: the CSR and the fused pair layout describe every corner exactly
once, the order is a permutation, and nothing is mutable."""

from __future__ import annotations

import numpy as np
import pytest

import clnormals
from clnormals.topology import REORDER_METHODS, SLOTS

from .helpers import procedural_mesh


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_adjacency_covers_every_corner_once(reorder):
    vertices, faces = procedural_mesh(2000, seed=4)
    faces = np.concatenate([faces, [[0, 0, 1]], np.tile(faces[:1], (9, 1))])  # repeated index, valence > SLOTS
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    n = topology.n_vertices
    assert sorted(topology.order.tolist()) == list(range(n))
    assert np.array_equal(topology.order[topology.rank], np.arange(n))
    internal = topology.internal_faces
    assert sorted(map(tuple, topology.order[internal])) == sorted(map(tuple, faces))

    offsets, corners = topology.csr_offsets, topology.csr_corners
    assert offsets[0] == 0 and offsets[-1] == 3 * len(faces) and sorted(corners.tolist()) == list(range(3 * len(faces)))
    owners = np.repeat(np.arange(n), np.diff(offsets))
    assert np.array_equal(internal.ravel()[corners], owners)

    # pairs: every (v, j, k) rotation of every face, from the slots and the overflow
    expected = sorted((int(f[k]), int(f[(k + 1) % 3]), int(f[(k + 2) % 3])) for f in internal for k in range(3))
    slots = topology.slots.reshape(SLOTS, n, 2)
    found = [(v, int(j), int(k)) for s in range(SLOTS) for v, (j, k) in enumerate(slots[s]) if not (j == v and k == v)]
    overflow_owner = np.repeat(np.arange(n), np.diff(topology.overflow_offsets))
    found += [(int(v), int(j), int(k)) for v, (j, k) in zip(overflow_owner, topology.overflow, strict=True)]
    padding_like = [t for t in expected if t[1] == t[0] and t[2] == t[0]]
    assert sorted(found) == sorted(t for t in expected if t not in padding_like)
    assert len(topology.overflow) > 0


def test_arrays_are_read_only():
    topology = clnormals.Topology([[0, 1, 2]], 3, reorder="rcm")
    for name in ("faces", "order", "rank", "internal_faces", "csr_offsets", "csr_corners", "slots"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(topology, name)[0] = 0


def test_rcm_improves_locality_of_a_shuffled_mesh():
    vertices, faces = procedural_mesh(20000, seed=1)
    shuffle = np.random.default_rng(0).permutation(len(vertices))
    faces = np.argsort(shuffle)[faces]
    spread_before = np.median(faces.max(axis=1) - faces.min(axis=1))
    topology = clnormals.Topology(faces, len(vertices), reorder="rcm")
    internal = topology.internal_faces
    assert np.median(internal.max(axis=1) - internal.min(axis=1)) < spread_before / 20


@pytest.mark.parametrize("method", REORDER_METHODS)
def test_reorder_mesh_keeps_the_mesh(method, queue):
    vertices, faces = procedural_mesh(3000, seed=9)
    new_vertices, new_faces, order = clnormals.reorder_mesh(vertices, faces, method=method)
    assert new_faces.dtype == np.int32 and order.dtype == np.int32
    assert np.array_equal(np.sort(order), np.arange(len(vertices)))
    assert np.all(np.diff(new_faces.min(axis=1)) >= 0)  # sorted by their smallest vertex
    assert np.array_equal(new_vertices, vertices[order])
    assert sorted(map(tuple, order[new_faces])) == sorted(map(tuple, faces))  # same triangles, same windings
    before = clnormals.vertex_normals(vertices, faces, queue=queue)
    after = clnormals.vertex_normals(new_vertices, new_faces, queue=queue)
    assert np.abs(after - before[order]).max() < 1e-6


def _morton_code_by_bits(cell: np.ndarray) -> int:
    """The Morton code of one (3,) cell, bit by bit (bit b of axis a to bit
    3b + a): the reference for reorder_mesh's shifts-and-masks codes."""
    return sum(((int(cell[axis]) >> bit) & 1) << (3 * bit + axis) for bit in range(21) for axis in range(3))


def test_morton_order_follows_the_codes_bit_by_bit():
    rng = np.random.default_rng(5)
    vertices = rng.normal(size=(400, 3)) * [3.0, 1.0, 0.2] + 7.0
    _, _, order = clnormals.reorder_mesh(vertices, np.zeros((0, 3), np.int32), method="morton")
    low, extent = vertices.min(axis=0), (vertices.max(axis=0) - vertices.min(axis=0)).max()
    cells = np.clip(((vertices - low) * ((2**21 - 1) / extent)).astype(np.int64), 0, 2**21 - 1)
    codes = np.array([_morton_code_by_bits(cell) for cell in cells], dtype=object)
    assert len(set(codes)) == len(codes)  # no ties: the order is the codes' alone
    assert list(order) == sorted(range(len(codes)), key=lambda i: codes[i])


def test_morton_order_depends_on_the_positions_alone():
    """The same mesh in any vertex order renumbers to the same vertices, and
    neighbours in the new order sit close (a shuffled order's steps are
    the mesh's size)."""
    vertices, faces = procedural_mesh(3000, seed=12)
    shuffle = np.random.default_rng(3).permutation(len(vertices))
    rank = np.empty_like(shuffle)
    rank[shuffle] = np.arange(len(shuffle))
    shuffled_vertices, shuffled_faces = vertices[shuffle], rank[faces]
    new_vertices, _, _ = clnormals.reorder_mesh(vertices, faces, method="morton")
    from_shuffled, _, _ = clnormals.reorder_mesh(shuffled_vertices, shuffled_faces, method="morton")
    assert np.array_equal(new_vertices, from_shuffled)
    step = np.median(np.linalg.norm(np.diff(new_vertices, axis=0), axis=1))
    shuffled_step = np.median(np.linalg.norm(np.diff(shuffled_vertices, axis=0), axis=1))
    assert step < shuffled_step / 10


def test_reorder_mesh_refuses_what_it_cannot_order():
    vertices, faces = procedural_mesh(200, seed=1)
    with pytest.raises(ValueError, match="method"):
        clnormals.reorder_mesh(vertices, faces, method="hilbert")
    broken = vertices.copy()
    broken[7] = np.inf
    with pytest.raises(ValueError, match="row 7"):
        clnormals.reorder_mesh(broken, faces, method="morton")
    same_point = np.ones((3, 3))
    assert list(clnormals.reorder_mesh(same_point, np.array([[0, 1, 2]]), method="morton")[2]) == [0, 1, 2]


def _topology_arrays(topology) -> dict:
    names = ("csr_offsets", "csr_corners", "slots", "overflow_offsets", "overflow", "overflow_vertices")
    names += ("corner_slots", "row_vertex", "corner_links", "slot_links")
    return {name: np.asarray(getattr(topology, name)) for name in names}


def _device_build_cases():
    rng = np.random.default_rng(21)
    vertices, faces = procedural_mesh(3000, seed=4)
    n = len(vertices)
    yield "procedural", faces, n
    # non-manifold edges, repeated indices, duplicated faces, isolated vertices
    messy = np.concatenate([faces, faces[:50], rng.integers(0, n, (400, 3)), [[7, 7, 8], [9, 9, 9], [3, 4, 3]]])
    yield "messy", messy, n + 5
    # a fan of 300 faces around vertex 0: past the kernel's 16-corner row
    # cache and past corner_slots' 255
    ring = np.arange(1, 301)
    yield "high valence", np.column_stack([np.zeros(300, np.int64), ring, ring % 300 + 1]), 301
    yield "no faces", np.zeros((0, 3), np.int64), 5
    random = rng.integers(0, 40, (200, 3))
    yield "small random", random, 40


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_device_build_gives_the_host_arrays(reorder, queue):
    # the OpenCL counting sort (kernels/topology_build.cl) must produce
    # exactly the arrays the Topology computes itself
    from clnormals.backends.opencl import topology_build

    if not topology_build.can_build(queue.device, clnormals.Topology([[0, 1, 2]], 3)):
        pytest.skip("device layouts are built on CPU devices only")
    for label, faces, n_vertices in _device_build_cases():
        host = clnormals.Topology(faces, n_vertices, reorder=reorder)
        device = clnormals.Topology(faces, n_vertices, reorder=reorder)
        topology_build.build_corner_links(queue, device)
        topology_build.build_fused_layout(queue, device)
        assert device.has_vertex_layout and device.has_fused_layout and device.has_corner_links
        expected, found = _topology_arrays(host), _topology_arrays(device)
        for name in expected:
            assert found[name].dtype == expected[name].dtype, (label, name)
            assert np.array_equal(found[name], expected[name]), (label, name)
        assert not found["slots"].flags.writeable


def test_device_build_is_used_by_the_kernels(queue, monkeypatch):
    # where the device builds layouts, the host's own builds never run
    from clnormals import topology as topology_module
    from clnormals.backends.opencl import topology_build

    vertices, faces = procedural_mesh(2000, seed=6)
    topology = clnormals.Topology(faces, len(vertices))
    if not topology_build.can_build(queue.device, topology):
        pytest.skip("device layouts are built on CPU devices only")

    def host_build(*args, **kwargs):
        raise AssertionError("the host built a layout the device should have")

    topology_module.slot_reach()  # the lookup table both builds share, made before the spies go in
    monkeypatch.setattr(topology_module.scipy.sparse, "csr_matrix", host_build)
    monkeypatch.setattr(topology_module, "_pair_bit", host_build)  # used by the host's slot_links only
    clnormals.corner_normals(vertices, topology, rule="fan", queue=queue)
    clnormals.vertex_normals(vertices, topology, method="fused", queue=queue)
    assert topology.has_vertex_layout and topology.has_fused_layout and topology.has_corner_links


def test_set_layout_checks_shapes():
    topology = clnormals.Topology([[0, 1, 2]], 3)
    with pytest.raises(ValueError, match="csr_offsets"):
        empty = np.zeros(0, np.int32)
        topology.set_vertex_layout(empty, empty, empty)
    with pytest.raises(ValueError, match="overflow_offsets"):
        topology.set_fused_layout(np.zeros((18, 2), np.int32), np.zeros(3, np.int32), np.zeros((0, 2), np.int32))
    with pytest.raises(ValueError, match="slot_links"):
        topology.set_corner_links(np.full(3, -1, np.int32), np.zeros(2, np.int32))
