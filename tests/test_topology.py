"""Topology: the CSR and the fused pair layout describe every corner exactly
once, the order is a permutation, and nothing is mutable."""

from __future__ import annotations

import numpy as np
import pytest

import clnormals
from clnormals.topology import SLOTS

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


def test_reorder_mesh_keeps_the_mesh(queue):
    vertices, faces = procedural_mesh(3000, seed=9)
    new_vertices, new_faces, order = clnormals.reorder_mesh(vertices, faces)
    assert np.array_equal(new_vertices, vertices[order])
    assert sorted(map(tuple, order[new_faces])) == sorted(map(tuple, faces))  # same triangles, same windings
    before = clnormals.vertex_normals(vertices, faces, queue=queue)
    after = clnormals.vertex_normals(new_vertices, new_faces, queue=queue)
    assert np.abs(after - before[order]).max() < 1e-6
