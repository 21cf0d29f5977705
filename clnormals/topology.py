"""Topology: a triangle mesh's connectivity, built once and reused for every
frame (docs/algorithms.md, "How it works").

Holds the caller's faces, an internal vertex order chosen for memory locality
(reverse Cuthill-McKee), and the vertex -> corner adjacency in two forms:

* a CSR over corners ``f * 3 + k`` (for the two-stage face kernel + gather);
* per-incidence vertex pairs (for the fused kernel): for each corner of v in
  a face rotated to ``(v, j, k)``, the pair ``(j, k)``; the first ``SLOTS``
  of each vertex in a column-major fixed-width table, the rest in a CSR.

All of it is numpy, vectorized, and computed lazily on first use.  The arrays
are read-only: a Topology never changes after it is made.
"""

from __future__ import annotations

import hashlib
from functools import cached_property

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from . import validate

SLOTS = 6
"""Fixed adjacency slots per vertex in the fused layout (6 = the valence of
a regular triangulation; the rest of a vertex's corners overflow to a CSR)."""


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _renumbered_faces(faces: np.ndarray, rank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(new_faces, face_order)``: (F, 3) int32 ``faces`` renumbered by
    ``rank`` (new index of each vertex) and sorted, stably, by their smallest
    vertex, so that face reads follow vertex reads; (F,) int32, the old index
    of each new face."""
    renumbered = rank[faces]
    by_min_vertex = np.argsort(renumbered.min(axis=1), kind="stable").astype(np.int32)
    return np.ascontiguousarray(renumbered[by_min_vertex], dtype=np.int32), by_min_vertex


class Topology:
    """Connectivity of a triangle mesh, independent of vertex positions.

    Parameters
    ----------
    faces : (F, 3) int array_like, counter-clockwise, indices in [0, n_vertices);
        or a ``trimesh.Trimesh`` (then n_vertices defaults to its vertex count)
    n_vertices : int, V
    reorder : None or "rcm"
        None (default) processes vertices in the caller's order.  "rcm"
        processes them internally in reverse Cuthill-McKee order, which keeps
        neighbours close in memory, at the price of permuting positions in
        and normals out on every call (two extra passes).  Measured here
        (benchmarks/vertex_normals.py) that pays only for badly ordered
        meshes (e.g. randomly shuffled); for a mesh you own, renumber it once
        with ``clnormals.reorder_mesh`` instead.  Results are always returned
        in the caller's order.

    Attributes
    ----------
    faces : (F, 3) int32, the caller's faces
    order : (V,) int32, caller index of internal vertex i
    rank : (V,) int32, internal index of caller vertex v (inverse of order)
    """

    def __init__(self, faces, n_vertices: int | None = None, *, reorder: str | None = None):
        if n_vertices is None:
            faces, n_vertices = validate.mesh_faces(faces)
        self.reorder = validate.reorder(reorder)
        n_vertices = int(n_vertices)
        self.faces = _frozen(validate.faces(faces, n_vertices))
        self.n_vertices = n_vertices

    @cached_property
    def token(self) -> str:
        """A digest of what defines the topology (faces, vertex count,
        reorder): equal for equal topologies, in any process.  A Dask worker
        keeps its device layouts by it (clnormals.dask)."""
        digest = hashlib.blake2b(np.ascontiguousarray(self.faces).tobytes(), digest_size=20)
        digest.update(f"{self.n_vertices}:{self.reorder}".encode())
        return digest.hexdigest()

    def __dask_tokenize__(self):
        return ("clnormals.Topology", self.token)

    def __getstate__(self) -> dict:
        # pickled (to a Dask worker, a process pool) as its faces alone: the
        # derived arrays are rebuilt where they are needed, and the device
        # layouts belong to a context, never to the object
        state = {"faces": np.asarray(self.faces), "n_vertices": self.n_vertices, "reorder": self.reorder}
        return {**state, "token": self.token}

    def __setstate__(self, state: dict) -> None:
        self.faces = _frozen(np.ascontiguousarray(state["faces"], dtype=np.int32))
        self.n_vertices = int(state["n_vertices"])
        self.reorder = state["reorder"]
        self.token = state["token"]

    @classmethod
    def from_mesh(cls, mesh, **kwargs) -> Topology:
        """Topology of a ``trimesh.Trimesh`` (its faces and vertex count)."""
        return cls(mesh.faces, len(mesh.vertices), **kwargs)

    @property
    def n_faces(self) -> int:
        return self.faces.shape[0]

    def __repr__(self) -> str:
        return f"Topology(n_vertices={self.n_vertices}, n_faces={self.n_faces}, reorder={self.reorder!r})"

    # -- internal order ----------------------------------------------------

    @cached_property
    def order(self) -> np.ndarray:
        if self.reorder is None or self.n_vertices == 0:
            return _frozen(np.arange(self.n_vertices, dtype=np.int32))
        f = self.faces
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
        cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
        graph = scipy.sparse.coo_matrix(
            (np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(self.n_vertices,) * 2
        ).tocsr()
        graph = graph + graph.T  # symmetric adjacency, whatever the windings
        order = scipy.sparse.csgraph.reverse_cuthill_mckee(graph.tocsr(), symmetric_mode=True)
        return _frozen(order.astype(np.int32))

    @property
    def is_reordered(self) -> bool:
        """True when the internal order differs from the caller's."""
        return self.reorder is not None and not np.array_equal(self.order, np.arange(self.n_vertices))

    @cached_property
    def faces_reordered(self) -> bool:
        """True when internal face i is not caller face i (``face_order``
        differs from the identity; possible even when ``is_reordered`` is
        False, since reordering also sorts the faces)."""
        return self.reorder is not None and not np.array_equal(self.face_order, np.arange(self.n_faces))

    @cached_property
    def rank(self) -> np.ndarray:
        rank = np.zeros(self.n_vertices, dtype=np.int32)
        rank[self.order] = np.arange(self.n_vertices, dtype=np.int32)
        return _frozen(rank)

    @cached_property
    def _internal(self) -> tuple[np.ndarray, np.ndarray | None]:
        if self.reorder is None:  # the face order only when asked for: 4 B a face to make
            return self.faces, None
        faces, by_min_vertex = _renumbered_faces(self.faces, self.rank)
        return _frozen(faces), _frozen(by_min_vertex)

    @property
    def internal_faces(self) -> np.ndarray:
        """(F, 3) int32: faces renumbered into the internal order and sorted
        by their smallest vertex (so face reads follow vertex reads); the
        caller's faces themselves when there is no reordering.  Corner k of
        internal face i is corner k of caller face ``face_order[i]``."""
        return self._internal[0]

    @property
    def face_order(self) -> np.ndarray:
        """(F,) int32, caller index of internal face i."""
        return self._identity_face_order if self.reorder is None else self._internal[1]

    @cached_property
    def _identity_face_order(self) -> np.ndarray:
        return _frozen(np.arange(self.n_faces, dtype=np.int32))

    # -- layouts computed elsewhere -------------------------------------------

    @property
    def has_vertex_layout(self) -> bool:
        """Whether the CSR exists yet (it is lazy; the corner slots follow
        from it)."""
        return "_csr" in self.__dict__

    @property
    def has_fused_layout(self) -> bool:
        """Whether the fused layout (slots and overflow) exists yet (it is lazy)."""
        return "_pairs" in self.__dict__

    def set_vertex_layout(self, csr_offsets, csr_corners, corner_slots) -> None:
        """Take the CSR and the corners' row slots from a faster builder (the
        OpenCL backend's counting sort on the device) instead of computing
        them here.  They must be exactly the arrays this class computes
        (int32 (V + 1,) and (3F,); ``corner_slots``: (3F,) uint8, each
        internal corner's position in its CSR row clipped at 255): tests
        compare them element for element."""
        n_vertices, n_corners = self.n_vertices, 3 * self.n_faces
        _check_layout_array("csr_offsets", csr_offsets, np.int32, (n_vertices + 1,))
        _check_layout_array("csr_corners", csr_corners, np.int32, (n_corners,))
        _check_layout_array("corner_slots", corner_slots, np.uint8, (n_corners,))
        self.__dict__["_csr"] = (_frozen(csr_offsets), _frozen(csr_corners))
        self.__dict__["_corner_slots"] = _frozen(corner_slots)

    def set_fused_layout(self, slots, overflow_offsets, overflow) -> None:
        """Take the fused layout from a faster builder (see set_vertex_layout):
        int32, shapes as the properties document."""
        n_vertices = self.n_vertices
        _check_layout_array("slots", slots, np.int32, (SLOTS * n_vertices, 2))
        _check_layout_array("overflow_offsets", overflow_offsets, np.int32, (n_vertices + 1,))
        _check_layout_array("overflow", overflow, np.int32, (int(overflow_offsets[-1]), 2))
        self.__dict__["_pairs"] = (_frozen(slots), _frozen(overflow_offsets), _frozen(overflow))

    @property
    def has_corner_links(self) -> bool:
        """Whether ``corner_links`` and ``slot_links`` exist yet (they are lazy)."""
        return "corner_links" in self.__dict__ and "slot_links" in self.__dict__

    def set_corner_links(self, corner_links, slot_links) -> None:
        """Take ``corner_links`` and ``slot_links`` from a faster builder
        (see set_vertex_layout)."""
        _check_layout_array("corner_links", corner_links, np.int32, (3 * self.n_faces,))
        _check_layout_array("slot_links", slot_links, np.int32, (self.n_vertices,))
        self.__dict__["corner_links"] = _frozen(corner_links)
        self.__dict__["slot_links"] = _frozen(slot_links)

    # -- vertex -> corner CSR (internal order) -------------------------------

    @cached_property
    def _csr(self) -> tuple[np.ndarray, np.ndarray]:
        vertex_of_corner = self.internal_faces.ravel()
        n_corners = vertex_of_corner.size
        # scipy's COO -> CSR is a counting sort in C (~7x faster than a stable
        # argsort); it keeps each row in increasing corner order: a fixed,
        # documented gather order, hence bit-reproducible sums
        matrix = scipy.sparse.csr_matrix(
            (np.ones(n_corners, np.int8), (vertex_of_corner, np.arange(n_corners, dtype=np.int32))),
            shape=(self.n_vertices, max(n_corners, 1)),
        )
        offsets = matrix.indptr.astype(np.int32)
        corners = matrix.indices.astype(np.int32)
        return _frozen(offsets), _frozen(corners)

    @property
    def csr_offsets(self) -> np.ndarray:
        """(V + 1,) int32 row starts of the internal vertex -> corner CSR."""
        return self._csr[0]

    @property
    def csr_corners(self) -> np.ndarray:
        """(3F,) int32 corners ``f * 3 + k`` (internal faces), row by row."""
        return self._csr[1]

    # -- fused layout ----------------------------------------------------------

    @cached_property
    def _pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v_count = self.n_vertices
        offsets, corners = self._csr
        faces = self.internal_faces
        # the pair (j, k) of every corner, built sequentially in face order,
        # then gathered into CSR order as one int64 per pair
        corner_pairs = np.empty((faces.shape[0], 3, 2), np.int32)  # every element set below
        corner_pairs[:, :, 0] = faces[:, [1, 2, 0]]
        corner_pairs[:, :, 1] = faces[:, [2, 0, 1]]
        pairs64 = corner_pairs.reshape(-1).view(np.int64)[corners]
        pairs = pairs64.view(np.int32).reshape(-1, 2)
        owner = np.repeat(np.arange(v_count, dtype=np.int32), np.diff(offsets))
        rank_in_row = np.arange(corners.size, dtype=np.int32) - offsets[owner]

        # slot s of vertex v at row s * V + v, initialised to (v, v), which adds
        # zero; pairs beyond the slots are written to a dummy last row instead
        slots = np.tile(np.repeat(np.arange(v_count, dtype=np.int32), 2).view(np.int64), SLOTS)
        slots = np.append(slots, np.int64(0))
        in_slot = rank_in_row < SLOTS
        slots[np.where(in_slot, rank_in_row.astype(np.int64) * v_count + owner, SLOTS * v_count)] = pairs64
        slots = slots[:-1].view(np.int32).reshape(SLOTS * v_count, 2)

        extra = ~in_slot
        overflow_counts = np.bincount(owner[extra], minlength=v_count)
        overflow_offsets = np.zeros(v_count + 1, dtype=np.int32)
        np.cumsum(overflow_counts, out=overflow_offsets[1:])
        overflow = np.ascontiguousarray(pairs[extra])  # already grouped by owner, in row order
        return _frozen(slots), _frozen(overflow_offsets), _frozen(overflow)

    @property
    def slots(self) -> np.ndarray:
        """(SLOTS * V, 2) int32 pairs (j, k); slot s of internal vertex v at row s * V + v."""
        return self._pairs[0]

    @property
    def overflow_offsets(self) -> np.ndarray:
        """(V + 1,) int32 row starts into ``overflow``."""
        return self._pairs[1]

    @cached_property
    def overflow_vertices(self) -> np.ndarray:
        """(n,) int32 internal vertices with a non-empty overflow row (more
        than SLOTS corners; from the CSR alone)."""
        return _frozen(np.flatnonzero(np.diff(self.csr_offsets) > SLOTS).astype(np.int32))

    @property
    def overflow(self) -> np.ndarray:
        """(n_overflow, 2) int32 pairs beyond the first SLOTS of each vertex."""
        return self._pairs[2]

    # -- corner layout (corner normals) -------------------------------------------

    @cached_property
    def _corner_ranks(self) -> np.ndarray:
        """(3F,) int32 position of each internal corner in its vertex's CSR row."""
        offsets, corners = self._csr
        owner = np.repeat(np.arange(self.n_vertices, dtype=np.int32), np.diff(offsets))
        ranks = np.empty(corners.size, dtype=np.int32)
        ranks[corners] = np.arange(corners.size, dtype=np.int32) - offsets[owner]
        return ranks

    @cached_property
    def _corner_slots(self) -> np.ndarray:
        """(3F,) uint8 position of each internal corner in its CSR row, clipped at 255."""
        return _frozen(np.minimum(self._corner_ranks, 255).astype(np.uint8))

    @property
    def corner_slots(self) -> np.ndarray:
        """(3F,) uint8 position of each internal corner in its vertex's CSR
        row (``csr_corners[csr_offsets[v] + s] == c`` for the slot s of
        corner c at v), clipped at 255."""
        return self._corner_slots

    @cached_property
    def row_vertex(self) -> np.ndarray:
        """(3F,) int32 internal vertex of the caller's corner ``f * 3 + k``."""
        if self.reorder is None:  # internal vertices and faces are the caller's
            return _frozen(self.faces.ravel())
        return _frozen(self.rank[self.faces].ravel())

    @cached_property
    def slot_links(self) -> np.ndarray:
        """(V,) int32 fan adjacency among the slots of each internal vertex
        (used for vertices with at most SLOTS corners only): bit
        ``s * 5 - s * (s - 1) / 2 + t - s - 1`` (for slots s < t) is set
        when ``corner_links`` joins the corners in slots s and t; bit 15 when
        those links connect all the vertex's corners; bits 16-18 hold
        min(corner count, SLOTS)."""
        links = self.corner_links
        ranks = self._corner_ranks
        linked = np.flatnonzero(links >= 0)
        s = ranks[linked]
        t = ranks[links[linked]]
        s, t = np.minimum(s, t), np.maximum(s, t)
        keep = (t < SLOTS) & (s != t)
        s, t = s[keep].astype(np.int64), t[keep].astype(np.int64)
        bits = np.left_shift(1, _pair_bit(s, t))
        owner = self.internal_faces.ravel()[linked[keep]]
        result = np.zeros(self.n_vertices, dtype=np.int64)
        np.bitwise_or.at(result, owner, bits)
        used = np.minimum(np.diff(self.csr_offsets), SLOTS).astype(np.int64)
        # bit 15: the links connect all used slots (the slots reached from slot 0, looked up by mask)
        everything = (np.int64(1) << used) - 1
        connected = (used <= 1) | ((slot_reach()[result] & everything) == everything)
        result |= connected.astype(np.int64) << 15
        result |= used << 16
        return _frozen(result.astype(np.int32))

    # -- edge adjacency (fan rule) ----------------------------------------------

    @cached_property
    def corner_links(self) -> np.ndarray:
        """(3F,) int32 edge adjacency of the internal corners.

        Corner ``c = f * 3 + k`` at vertex v is the tail of the half-edge
        ``v -> internal_faces[f, k+1]``.  If that edge is manifold and
        consistently wound (exactly two half-edges, in opposite directions,
        not a loop ``v -> v``), ``corner_links[c]`` is the corner at v of
        the face on the other side; otherwise -1.  Walking ``c ->
        corner_links[c]`` turns around v; the links are symmetric.
        """
        faces = self.internal_faces
        tails = faces.ravel().astype(np.int64)
        heads = faces[:, [1, 2, 0]].ravel().astype(np.int64)
        keys = np.minimum(tails, heads) * max(self.n_vertices, 1) + np.maximum(tails, heads)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        links = np.full(tails.size, -1, dtype=np.int32)
        if tails.size < 2:
            return _frozen(links)
        # position i starts a run of exactly two equal keys
        equal_next = sorted_keys[1:] == sorted_keys[:-1]
        pair_start = np.flatnonzero(equal_next)
        single_before = np.ones(pair_start.size, dtype=bool)
        single_before[pair_start > 0] = ~equal_next[pair_start[pair_start > 0] - 1]
        single_after = np.ones(pair_start.size, dtype=bool)
        inner = pair_start + 1 < equal_next.size
        single_after[inner] = ~equal_next[pair_start[inner] + 1]
        pair_start = pair_start[single_before & single_after]
        one, other = order[pair_start], order[pair_start + 1]
        opposite = (tails[one] == heads[other]) & (tails[other] == heads[one]) & (tails[one] != heads[one])
        one, other = one[opposite], other[opposite]
        # the corner at the tail of `one` in the other face is that face's
        # corner at the head of `other`: the next corner of that face
        links[one] = (other - other % 3 + (other + 1) % 3).astype(np.int32)
        links[other] = (one - one % 3 + (one + 1) % 3).astype(np.int32)
        return _frozen(links)


def _check_layout_array(name: str, array: np.ndarray, dtype, shape: tuple) -> None:
    """ValueError unless a layout array handed to a Topology has this dtype and shape."""
    if array.dtype != dtype or array.shape != shape:
        raise ValueError(f"{name}: expected {np.dtype(dtype).name} {shape}; found {array.dtype} {array.shape}")


def _pair_bit(s: int, t: int) -> int:
    """Bit of the slot pair (s, t), s < t, in ``Topology.slot_links``."""
    return s * 5 - s * (s - 1) // 2 + t - s - 1


_REACH: np.ndarray | None = None


def slot_reach() -> np.ndarray:
    """(2**15,) uint8: for each mask of slot pairs (bit ``_pair_bit(s, t)``
    for s < t < SLOTS, as in ``Topology.slot_links``), the slots connected
    to slot 0, as bits.  Five sweeps over the 15 pairs (a path between six
    slots has at most five links), vectorized over all masks; made once
    (~15 ms), read-only, and shared with the device build."""
    global _REACH
    if _REACH is None:
        masks = np.arange(1 << (SLOTS * (SLOTS - 1) // 2), dtype=np.int64)
        reach = np.ones_like(masks)
        pairs = [(s, t) for s in range(SLOTS) for t in range(s + 1, SLOTS)]
        for _ in range(SLOTS - 1):
            for s, t in pairs:
                joined = (masks >> _pair_bit(s, t)) & 1
                touches = ((reach >> s) | (reach >> t)) & 1
                reach |= (joined & touches) * ((1 << s) | (1 << t))
        _REACH = _frozen(reach.astype(np.uint8))
    return _REACH


REORDER_METHODS = ("rcm", "morton")
"""The vertex orders ``reorder_mesh`` offers."""

_MORTON_BITS = 21
"""Bits a coordinate in ``_morton_order``'s codes (3 x 21 = 63 of a uint64)."""


def _spread_bits(values: np.ndarray) -> np.ndarray:
    """(n,) uint64: each value's low _MORTON_BITS bits moved to every third
    bit (bit i to bit 3i), so that three of them interleave by shifts."""
    x = values.astype(np.uint64) & np.uint64((1 << _MORTON_BITS) - 1)
    for shift, mask in (
        (32, 0x001F00000000FFFF),
        (16, 0x001F0000FF0000FF),
        (8, 0x100F00F00F00F00F),
        (4, 0x10C30C30C30C30C3),
        (2, 0x1249249249249249),
    ):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def _morton_order(positions: np.ndarray) -> np.ndarray:
    """(V,) int32: the vertices along the Morton (Z-order) curve of their
    positions ((V, 3) finite floats), quantized to 2**21 cells an axis of
    their bounding cube; ties in caller order.  All points in one place:
    the caller's order."""
    points = np.asarray(positions, dtype=np.float64)
    if not len(points):
        return np.zeros(0, dtype=np.int32)
    low = points.min(axis=0)
    extent = float((points.max(axis=0) - low).max())
    if not extent > 0.0:
        return np.arange(len(points), dtype=np.int32)
    cells = (1 << _MORTON_BITS) - 1
    quantized = np.clip(((points - low) * (cells / extent)).astype(np.int64), 0, cells)
    codes = _spread_bits(quantized[:, 0])
    codes |= _spread_bits(quantized[:, 1]) << np.uint64(1)
    codes |= _spread_bits(quantized[:, 2]) << np.uint64(2)
    return np.argsort(codes, kind="stable").astype(np.int32)


def reorder_mesh(vertices, faces=None, *, method: str = "rcm") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Renumber a mesh once for memory locality.

    Kernels gather each vertex's neighbours; when neighbours sit close in
    memory that is faster (see benchmarks/vertex_normals.py).  Unlike
    ``Topology(reorder="rcm")`` this costs nothing per call afterwards: keep
    the renumbered mesh, and map back with ``order`` if ever needed.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces : (F, 3) int array_like
    method : "rcm" (default), reverse Cuthill-McKee over the vertex graph:
        the order a Topology's first call and the "fused" and "gather"
        methods read fastest; or "morton", the vertices along a Morton
        (Z-order) curve of their positions (which must be finite): the
        order the cluster layout, a reused Topology's default from its
        second call, reads fastest, and quicker to make.  Measured at 2.22M
        vertices (docs/performance.md, "Thirteenth session"; one process,
        alternated): the cluster layout 19.3 ms a call after "morton"
        against 20.4 after "rcm" and 20.9 in file order; "fused" 23.9
        against 20.2 after "rcm"; made in 0.5 s against ~2.8.

    Returns
    -------
    new_vertices : (V, 3), ``vertices[order]`` (dtype kept)
    new_faces : (F, 3) int32, the same triangles (windings kept), renumbered
        and sorted by their smallest vertex
    order : (V,) int32, ``new_vertices[i] = vertices[order[i]]``
    """
    vertices, faces = validate.split_mesh(vertices, faces, "faces")
    vertices = np.asarray(vertices)
    if method not in REORDER_METHODS:
        raise ValueError(f"method must be one of {REORDER_METHODS}; found {method!r}")
    if method == "rcm":
        topology = Topology(faces, len(vertices), reorder="rcm")
        return vertices[topology.order], np.array(topology.internal_faces), np.array(topology.order)
    faces = validate.faces(faces, len(vertices))
    order = _morton_order(validate.positions(vertices)[0])
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order), dtype=np.int32)
    return vertices[order], _renumbered_faces(faces, rank)[0], order
