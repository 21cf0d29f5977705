"""OpenCL: vertex normals over clusters (kernels/cluster_build.cl,
kernels/vertex_normals_clusters.cl; docs/algorithms.md, "Clusters").

A cluster is up to ``group`` vertices that sit together in space (a range
of their Morton order) with the triangles touching them and a table of the
vertices those triangles use (<= the device's Limits.table: 10-bit local
ids).  One work-group per cluster gathers the table's positions into local
memory once, computes each triangle's terms once, and sums them per owned vertex
in the vertex's CSR order; the few vertices whose 1-ring alone passes the
limits are summed by a per-vertex kernel with the same terms in the same
order.  So the result is independent of the cut: the same bits whatever
the positions the layout was built from.

The layout is built on the device from each vertex's degree and each
corner's slot in its CSR row (the counting sort's counts, without its
scatter, where the Topology has no CSR yet: topology_build.corner_slots):
the rows are laid out in the Morton order once (walk_entries), then every
candidate cluster is built into a fixed-size slot, in rounds: those past a
limit are cut in two and built again, a single vertex past them is listed.
A kernel then packs the slots of the clusters that fit.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from ...topology import Topology
from ...validate import WEIGHTINGS
from . import buffers, row_order, topology_build
from .programs import kernels
from .topology_build import exclusive_scan


@dataclass(frozen=True)
class Limits:
    """A cluster's limits on one device, compiled into its kernels."""

    group: int
    """Preferred owned vertices per cluster (the GPU form's work-group size)."""
    table: int
    """Most vertices a cluster's triangles may touch (local ids are 10-bit: <= 1024)."""
    triangles: int
    """Most triangles of a cluster."""

    @property
    def hash(self) -> int:
        """The build's private hash table of halo vertices: the least power of two >= 2 table."""
        return 1 << (2 * self.table - 1).bit_length()

    @property
    def local_bytes(self) -> int:
        """A work-group's local arrays with the angle and max weightings:
        16 B per table entry's point (a float4), 16 B per triangle's term,
        12 B per triangle's corner weights (the other weightings: 12 B a
        triangle less; the GPU form: 4 B more)."""
        return 16 * self.table + 28 * self.triangles


LARGE = Limits(group=384, table=768, triangles=1024)
"""Measured on PoCL here (2.22M vertices, kernel alone, one process, the
same bits): 256 owned vertices (table 512) against SMALL, area 36.5 -> 34.2
ms and angle 56.8 -> 50.4, from 1.60 to 1.43 table entries per vertex (halo
gathers) and 1.29 to 1.21 triangles per face (cross products computed
twice); then, once a cluster's vertices were in caller order
(caller_order_within_blocks), 384 (table 768) against 256: area 23.0 ->
22.0 and 23.6 -> 22.5, angle 35.3 -> 34.0, shuffled 45.1 -> 43.6, at 1.36
table entries a vertex and 1.17 triangles a face (512 with 2048 triangles:
no better, shuffled slower).  Its weighted kernels take 40 KB of local
memory."""
SMALL = Limits(group=128, table=256, triangles=512)
"""For a device with less local memory than LARGE needs with room to spare
(OpenCL guarantees 32 KB); ~18 KB a group."""


def limits(device: cl.Device) -> Limits:
    """The cluster limits for ``device``: LARGE where 48 KB of local memory
    or more leaves it room, else SMALL."""
    return LARGE if device.local_mem_size >= 48 * 1024 else SMALL


TRIANGLE_PAD = 8
"""Entries past the last cluster's triangles: the CPU form of the kernels
reads 8 at a time (CLN_LANES)."""


def lanes(device: cl.Device) -> int:
    """The cluster kernels' form for ``device`` (CLN_LANES): 8, each
    work-item taking eight triangles and eight vertices in float8, on a CPU
    (which runs a group's work-items one after another); 1 elsewhere."""
    return 8 if buffers.is_cpu(device) else 1


@dataclass
class ClusterLayout:
    """A Topology's cluster layout on one context (device buffers).

    ranges : (C, 2) int32, each cluster's owned [start, end) in the sequence
    table_offsets, triangle_offsets : (C + 1,) int32
    table : caller vertex ids, a cluster's owned vertices then its halo
    triangles : uint32, three 10-bit local corner ids per triangle (and
        TRIANGLE_PAD entries after the last, never used)
    entry_offsets : (V + 1,) int32 by sequence index; entries uint16
    listed* : the vertices no cluster takes, with their faces in caller ids
    listed (host) : (n_listed,) int32, those vertices' caller ids; every
        other vertex is owned by exactly one cluster
    works_in_sequence : whether the cluster kernels read the positions
        brought to sequence order (row_order.enqueue_to_sequence, with
        sequence_table) and the vertex kernel writes its normals by
        sequence index, which restore_order then brings to caller order
        (in_sequence_pays decides it); else they read, and it writes, by
        caller id
    streams_rows : whether the vertex kernel writes its rows by caller id
        with streaming stores where its form has them (from
        STREAMING_MIN_VERTICES vertices)
    """

    group: int
    n_clusters: int
    n_listed: int
    buffers: dict[str, cl.Buffer]
    sizes: dict[str, int]  # element counts, for tests and docs/performance.md
    listed: np.ndarray
    n_vertices: int
    works_in_sequence: bool
    streams_rows: bool


def _build_program(context: cl.Context) -> dict[str, cl.Kernel]:
    """The kernels of cluster_build.cl, built with the device's limits."""
    bounds = limits(context.devices[0])
    return kernels(
        context, "cluster_build.cl", CLN_TABLE=bounds.table, CLN_TRIANGLES=bounds.triangles, CLN_HASH=bounds.hash
    )


BOX_SAMPLE = 65536
"""Positions the Morton grid's box is taken from (evenly strided): any box
gives a valid order, points outside it are clamped to its faces."""


def _morton_box(positions: np.ndarray) -> tuple[np.ndarray, float]:
    """The Morton grid's low corner ((3,) float64) and scale (cells per
    unit, 0 for a box of no extent), from an evenly strided sample of
    BOX_SAMPLE of ``positions`` ((V, 3), V >= 1)."""
    n = positions.shape[0]
    sample = np.ascontiguousarray(positions[:: max(1, n // BOX_SAMPLE)].T)  # rows reduce ~50x faster than columns
    low, high = sample.min(axis=1).astype(np.float64), sample.max(axis=1).astype(np.float64)
    extent = float((high - low).max())
    scale = min(1023.0 / extent, 1e38) if extent > 0 else 0.0  # a float32 even for a tiny box (device frames)
    return low, scale


def enqueue_morton_keys(queue: cl.CommandQueue, positions: np.ndarray, box: tuple[np.ndarray, float] | None = None):
    """Enqueue the Morton keys of ``positions``; returns a function that
    waits for them and returns them sorted (the device may run other
    kernels meanwhile, while the host sorts).  The keys: (V,) uint64,
    ``code << 32 | i`` for each index i of ``positions`` ((V, 3) float32),
    code its Morton (Z-curve) code in a
    1024^3 grid over their bounding box (that of an evenly strided sample of
    BOX_SAMPLE; ``box``: that box as _morton_box gives it, if the caller
    has it).  So the low 32 bits, in order, are the Morton order, ties by
    index.

    The codes come from one kernel pass (cluster_build.cl, morton_keys), then
    one sort of the keys (~4x faster here than an argsort).  The numpy
    passes this replaces took ~170-250 ms at 2.22M vertices."""
    n = positions.shape[0]
    if n == 0:
        return lambda: np.zeros(0, np.uint64)
    low, scale = box if box is not None else _morton_box(positions)
    program = _build_program(queue.context)
    keys = _output(queue, np.empty(n, np.uint64))
    packed = np.ascontiguousarray(positions, np.float32)
    source, uploaded = buffers.upload(queue, packed)
    inputs = [packed, source]  # alive until the kernel is done (zero-copy)
    done = buffers.launch(
        program["morton_keys"],
        queue,
        n,
        source,
        *np.float32(low),
        np.float32(scale),
        keys.buffer,
        np.int32(n),
        wait_for=uploaded,
    )

    def sorted_keys() -> np.ndarray:
        array = keys.fetch([done])
        inputs.clear()
        array.sort()
        return array

    return sorted_keys


def _corner_slots(queue: cl.CommandQueue, topology: Topology) -> topology_build.CornerSlots:
    """Each vertex's degree and each corner's slot in its row: from the CSR
    where the Topology has one or the device cannot build it, else by the
    device's counting sort without its scatter (topology_build.corner_slots)."""
    if topology.has_vertex_layout or not topology_build.can_build(queue.device, topology):
        context = queue.context
        degrees = buffers.constant(context, np.diff(topology.csr_offsets).astype(np.int32))
        slots = buffers.constant(context, topology.corner_slots)
        return topology_build.CornerSlots(degrees, slots, cl.enqueue_marker(queue))
    return topology_build.corner_slots(queue, topology)


def _sequence(queue: cl.CommandQueue, program, keys: np.ndarray, degrees: cl.Buffer, wait_for):
    """The vertices in the order of ``keys``' low 32 bits (caller_order_within_blocks): host
    ``sequence`` ((V,) int32, internal ids) and ``entry_offsets`` ((V + 1,)
    int32, where each sequence index's CSR row starts), the same two on the
    device, and there each vertex's (sequence index, row start) (kernels
    sequence_arrays and vertex_rows; numpy's scattered gathers took ~150 ms
    at 2.22M), from ``degrees`` ((V,) int on the device, each vertex's
    number of corners, written once ``wait_for`` completes).  Returns
    ``(sequence, entry_offsets, device_buffers)``, the buffers by name:
    "sequence", "entry_offsets", "rows"."""
    context = queue.context
    n = len(keys)
    sequence = _output(queue, np.empty(n, np.int32))
    by_sequence = _output(queue, np.empty(n, np.int32))
    done = buffers.launch(
        program["sequence_arrays"],
        queue,
        n,
        buffers.constant(context, keys),
        degrees,
        sequence.buffer,
        by_sequence.buffer,
        np.int32(n),
        wait_for=wait_for,
    )
    entry_offsets = exclusive_scan(by_sequence.fetch([done]))
    sequence.fetch([done])
    device = {"sequence": sequence.buffer, "entry_offsets": buffers.constant(context, entry_offsets)}
    device["rows"] = buffers.new_buffer(context, 8 * n)
    buffers.poison(queue, device["rows"], 8 * n)
    buffers.launch(
        program["vertex_rows"], queue, n, device["sequence"], device["entry_offsets"], device["rows"], np.int32(n)
    )
    return sequence.array, entry_offsets, device


def caller_order_within_blocks(keys: np.ndarray, group: int, order: np.ndarray | None) -> np.ndarray:
    """The vertex order the layout is cut from: the Morton order of
    ``keys`` (sorted, as enqueue_morton_keys returns them), with each block
    of ``group`` vertices (a first-round candidate cluster) in increasing
    caller id.  A cluster's owned vertices are then read and written in
    address order: at 2.22M vertices in file order, the vertex kernel took
    23.0 against 25.0 ms (the same bits; shuffled vertices, no change).
    Returns the internal vertex ids as (V,) uint64, the form ``_sequence``
    reads (their low 32 bits).  ``order``: the caller id of each internal
    vertex, or None where they are the same."""
    ids = (keys & np.uint64(0xFFFFFFFF)).astype(np.int32)
    whole = len(ids) - len(ids) % group
    if order is None:  # caller ids are the internal ids: sort the ids themselves
        ids[:whole].reshape(-1, group).sort(axis=1)
        ids[whole:].sort()
    else:
        callers = order[ids]
        within = callers[:whole].reshape(-1, group).argsort(axis=1)
        ids[:whole] = np.take_along_axis(ids[:whole].reshape(-1, group), within, axis=1).ravel()
        ids[whole:] = ids[whole:][np.argsort(callers[whole:])]
    return ids.astype(np.uint64)


IN_SEQUENCE_MIN_VERTICES = 1 << 18
"""The fewest vertices for which in_sequence_pays may hold.  Shuffled
vertices, the vertex kernel straight against by sequence index and then
restore_order (kernel times, one process): 0.72 against 0.79 ms on the
bunny (35k vertices, whose rows stay in cache), 2.60 against 2.63 at 140k,
7.97 against 7.56 at 0.56M, 36.5 against 33.1 at 2.22M."""

STREAMING_MIN_VERTICES = 1 << 18
"""The fewest vertices for which the vertex kernel's rows go out as
streaming stores (on an x86 CPU; elsewhere they are plain either way).
Host to host, the streaming stores against plain ones, paired in one
process (an Intel Xeon, 2026-12-18): +0.07 ms of 0.53 on the bunny (35k
vertices, whose 0.4 MB of rows stay in cache, for the caller to read too),
-0.14 of 5.1 at 0.56M, -2.8 of 23.4 at 2.22M."""

IN_SEQUENCE_LINES = 0.7
"""The output cache lines per vertex (64-byte lines of 12-byte rows) a
cluster's owned vertices touch, at and above which in_sequence_pays
holds.  Measured on the bunny subdivided 2-3x: 0.35 in file order; ~1.0
shuffled (1.00), shuffled within runs of 4,096 ids (0.97) and sorted by x
(0.96), where the kernel took 36.4 against 33.1 ms, and 32.4 against 27.2
(2.22M vertices, straight against by sequence index)."""


def rows_lines_per_vertex(callers: np.ndarray, group: int) -> float:
    """The 64-byte lines of (V, 3) float32 rows that each block of
    ``group`` consecutive entries of ``callers`` ((V,) int, caller ids in
    sequence order, increasing within each block, as
    caller_order_within_blocks leaves them) touches, summed, per vertex."""
    if len(callers) == 0:
        return 0.0
    lines = callers.astype(np.int64) * 12 // 64
    new_line = np.ones(len(lines), bool)
    new_line[1:] = lines[1:] != lines[:-1]
    new_line[::group] = True  # each block starts on a line of its own
    return float(np.count_nonzero(new_line)) / len(lines)


def in_sequence_pays(device: cl.Device, callers: np.ndarray, group: int) -> bool:
    """Whether a layout with these owned vertices (``callers`` as
    rows_lines_per_vertex takes them) writes its vertex normals by sequence
    index, then restores them to caller order.  A caller order whose
    neighbours lie far apart (shuffled, sorted along an axis) makes each
    12-byte row a write to its own cache line, and written at random the
    lines cost more than the second pass's sequential writes and
    prefetched reads.  Only with the CPU form (measured there; a GPU keeps
    the straight writes) and only from IN_SEQUENCE_MIN_VERTICES."""
    if lanes(device) != 8 or len(callers) < IN_SEQUENCE_MIN_VERTICES:
        return False
    return rows_lines_per_vertex(callers, group) >= IN_SEQUENCE_LINES


def build(queue: cl.CommandQueue, topology: Topology, positions: np.ndarray, group: int) -> ClusterLayout | None:
    """The cluster layout of ``topology`` on ``queue``'s context, its
    clusters cut from the Morton order of ``positions`` ((V, 3) float32,
    caller order: only their locality matters) into ranges of ``group``,
    each range's vertices in caller order (caller_order_within_blocks).

    None (nothing built) where the Morton box has no extent: points all
    equal, such as a pipeline's warm-up frame of zeros, give every vertex
    one cell, and a layout cut from their index order read ~2x the table
    entries (2.95 against 1.43 a vertex at 2.22M) and ran ~1.5x as long."""
    context = queue.context
    n_vertices = topology.n_vertices
    program = _build_program(context)
    bounds = limits(context.devices[0])
    internal_positions = positions[topology.order] if topology.is_reordered else positions
    box = _morton_box(internal_positions) if n_vertices else None
    if box is not None and box[1] == 0:
        return None
    sort_keys = enqueue_morton_keys(queue, internal_positions, box)
    corners = _corner_slots(queue, topology)  # on the device while the host sorts the keys
    keys = caller_order_within_blocks(sort_keys(), group, topology.order if topology.is_reordered else None)
    sequence, entry_offsets, device = _sequence(queue, program, keys, corners.degrees, [corners.done])
    n_entries = int(entry_offsets[-1])
    constant = lambda array: buffers.constant(context, array)  # noqa: E731
    sequence_buffer, entry_offsets_buffer = device["sequence"], device["entry_offsets"]
    # scratch from buffers.spares, given back once the build's kernels are done: a fresh 213 MB walk
    # (2.22M vertices) faulted in at 90-180 ms among other work here, against ~70 ms for a kept one
    spare: dict[str, cl.Buffer] = {}
    walk = _scratch(context, spare, "cluster_walk", 48 * topology.n_faces)
    walk = _walk(queue, program, topology, device["rows"], corners.slots, walk)
    entries = buffers.new_buffer(context, 2 * n_entries)
    buffers.poison(queue, entries, 2 * n_entries)

    starts = np.arange(0, n_vertices, group, dtype=np.int32)
    candidates = np.stack([starts, np.minimum(starts + group, n_vertices)], axis=1).astype(np.int32)
    rounds, listed = [], [np.zeros(0, np.int32)]  # rounds: (ranges, sizes, table slots, triangle slots)
    while len(candidates):
        n = len(candidates)
        sizes = _output(queue, np.empty((n, 2), np.int32))
        in_spares = spare if not rounds else None  # later rounds hold a few cut clusters
        table = _scratch(context, in_spares, "cluster_table_slots", 4 * n * bounds.table)
        triangles = _scratch(context, in_spares, "cluster_triangle_slots", 4 * n * bounds.triangles)
        # the tests' NaN bits: a slot the pack reads unwritten shows
        buffers.poison(queue, table, 4 * n * bounds.table)
        buffers.poison(queue, triangles, 4 * n * bounds.triangles)
        built = buffers.launch(
            program["build_clusters"],
            queue,
            n,
            constant(candidates),
            sequence_buffer,
            entry_offsets_buffer,
            walk,
            sizes.buffer,
            table,
            triangles,
            entries,
            np.int32(n),
        )
        fits = sizes.fetch([built])[:, 0] >= 0
        rounds.append((candidates, sizes.array, table, triangles))
        failed = candidates[~fits]
        single = failed[:, 1] - failed[:, 0] == 1
        listed.append(failed[single, 0])
        failed = failed[~single]
        middle = (failed[:, 0] + failed[:, 1]) // 2
        candidates = np.concatenate(
            [np.stack([failed[:, 0], middle], axis=1), np.stack([middle, failed[:, 1]], axis=1)]
        ).astype(np.int32)

    packed = _pack(queue, program, topology, rounds)
    buffers.spares.give(context, {**corners.spares, **spare})  # every kernel reading them has completed
    layout_buffers = {
        "ranges": constant(packed.ranges),
        "table_offsets": constant(packed.table_offsets),
        "table": packed.table,
        "triangle_offsets": constant(packed.triangle_offsets),
        "triangles": packed.triangles,
        "entry_offsets": entry_offsets_buffer,
        "entries": entries,
        "sequence": sequence_buffer,  # for the corner stage's maps (corner_maps, _sequence_connected)
    }
    listed_vertices = sequence[np.concatenate(listed)]
    layout_buffers.update(_listed_buffers(queue, topology, listed_vertices))
    listed_callers = topology.order[listed_vertices] if topology.is_reordered else listed_vertices
    return ClusterLayout(
        group=group,
        n_clusters=len(packed.ranges),
        n_listed=len(listed_vertices),
        buffers=layout_buffers,
        sizes={
            "table": int(packed.table_offsets[-1]),
            "triangles": int(packed.triangle_offsets[-1]),
            "entries": n_entries,
        },
        listed=np.ascontiguousarray(listed_callers, np.int32),
        n_vertices=n_vertices,
        # the in-sequence route restores by each caller vertex's sequence index: not for internal ids
        works_in_sequence=not topology.is_reordered and in_sequence_pays(context.devices[0], sequence, group),
        streams_rows=n_vertices >= STREAMING_MIN_VERTICES,
    )


KEPT_SCRATCH_BYTES = 256 << 20
"""The largest build scratch buffer kept in ``buffers.spares`` between
builds (the walk is 48 B a face: 213 MB at 2.22M vertices); a larger one is
fresh each build and freed after it, rather than held on the context for
good (the one-shot accumulators' budget, vertex_stream.SCRATCH_BYTES)."""


def _scratch(context: cl.Context, spare: dict | None, name: str, nbytes: int) -> cl.Buffer:
    """A read-write buffer of at least ``nbytes``: from ``buffers.spares``
    and recorded in ``spare`` (for giving back), or new if ``spare`` is None
    or ``nbytes`` passes KEPT_SCRATCH_BYTES."""
    if spare is None or nbytes > KEPT_SCRATCH_BYTES:
        return buffers.new_buffer(context, nbytes)
    spare[name] = buffers.spares.take(context, name, nbytes)
    return spare[name]


def _walk(
    queue: cl.CommandQueue,
    program: dict[str, cl.Kernel],
    topology: Topology,
    rows: cl.Buffer,
    slots: cl.Buffer,
    walk: cl.Buffer,
) -> cl.Buffer:
    """Fill ``walk`` ((3F,) int4, at least 48 F bytes) on the device: the
    CSR rows in sequence order, each corner with its face's corners'
    sequence indices and row slots (walk_entries), from ``slots`` ((3F,)
    uchar, each corner's slot in its row).  Returns it."""
    context = queue.context
    n_faces = topology.n_faces
    buffers.poison(queue, walk, 48 * n_faces)
    buffers.launch(
        program["walk_entries"],
        queue,
        n_faces,
        buffers.constant(context, topology.internal_faces),
        rows,
        slots,
        walk,
        np.int32(n_faces),
    )
    return walk


@dataclass
class _Packed:
    ranges: np.ndarray  # (C, 2) int32, by start
    table_offsets: np.ndarray  # (C + 1,) int32
    triangle_offsets: np.ndarray  # (C + 1,) int32
    table: cl.Buffer
    triangles: cl.Buffer


def _pack(queue: cl.CommandQueue, program: dict[str, cl.Kernel], topology: Topology, rounds: list) -> _Packed:
    """The clusters that fit, in order of their ranges, their slots packed
    on the device (pack_clusters) in caller ids.  ``rounds``: for each
    round of build_clusters, (candidate ranges, sizes, table, triangles)."""
    fitting = [np.flatnonzero(sizes[:, 0] >= 0) for _, sizes, _, _ in rounds]
    ranges = np.concatenate([r[0][slots] for r, slots in zip(rounds, fitting, strict=True)])
    sizes = np.concatenate([r[1][slots] for r, slots in zip(rounds, fitting, strict=True)])
    by_start = np.argsort(ranges[:, 0], kind="stable")
    table_offsets = exclusive_scan(sizes[by_start, 0])
    triangle_offsets = exclusive_scan(sizes[by_start, 1])
    destination = np.empty(len(by_start), np.int64)  # each fitting cluster's place, in round order
    destination[by_start] = np.arange(len(by_start))
    context = queue.context
    n_table, n_triangles = int(table_offsets[-1]), int(triangle_offsets[-1])
    table = buffers.new_buffer(context, 4 * n_table)
    triangles = buffers.new_buffer(context, 4 * (n_triangles + TRIANGLE_PAD))
    buffers.poison(queue, table, 4 * n_table)
    buffers.poison(queue, triangles, 4 * (n_triangles + TRIANGLE_PAD))
    # read only when reordered (an identity order is a 4 B/vertex array to make and read)
    order = buffers.constant(context, topology.order if topology.is_reordered else np.zeros(1, np.int32))
    moved, events, kept = 0, [], []  # kept: the moves' host arrays, until the kernels are done
    for (_, round_sizes, round_table, round_triangles), slots in zip(rounds, fitting, strict=True):
        to = destination[moved : moved + len(slots)]
        moved += len(slots)
        if not len(slots):
            continue
        moves = np.empty((len(slots), 5), np.int32)
        moves[:, 0] = slots
        moves[:, 1:3] = round_sizes[slots]
        moves[:, 3] = table_offsets[to]
        moves[:, 4] = triangle_offsets[to]
        kept.append(moves)
        events.append(
            buffers.launch(
                program["pack_clusters"],
                queue,
                len(slots),
                buffers.constant(context, moves),
                round_table,
                round_triangles,
                order,
                np.int32(topology.is_reordered),
                table,
                triangles,
                np.int32(len(slots)),
            )
        )
    if events:
        cl.wait_for_events(events)
    return _Packed(np.ascontiguousarray(ranges[by_start]), table_offsets, triangle_offsets, table, triangles)


def _listed_buffers(queue: cl.CommandQueue, topology: Topology, listed: np.ndarray) -> dict[str, cl.Buffer]:
    """The rows of the listed (internal) vertices: caller ids, CSR row
    offsets, each corner's face in caller ids and which corner it is.  Only
    a mesh with listed vertices (few, of ~128 corners or more) needs the
    CSR: built here on the device where it can be."""
    context = queue.context
    if not listed.size:
        empty = np.zeros(0, np.int32)
        return {name: buffers.constant(context, empty) for name in ("listed", "listed_faces", "listed_corners")} | {
            "listed_offsets": buffers.constant(context, np.zeros(1, np.int32))
        }
    if topology_build.can_build(queue.device, topology):
        topology_build.build_vertex_layout(queue, topology)
    csr_offsets, csr_corners = topology.csr_offsets, topology.csr_corners
    starts, ends = csr_offsets[listed], csr_offsets[listed + 1]
    corners = np.concatenate([csr_corners[s:e] for s, e in zip(starts, ends, strict=True)] or [np.zeros(0, np.int32)])
    faces = topology.internal_faces[corners // 3]
    if topology.is_reordered:
        faces, listed = topology.order[faces], topology.order[listed]
    constant = lambda array: buffers.constant(context, array)  # noqa: E731
    return {
        "listed": constant(listed.astype(np.int32)),
        "listed_offsets": constant(exclusive_scan(ends - starts)),
        "listed_faces": constant(np.ascontiguousarray(faces, np.int32)),
        "listed_corners": constant((corners % 3).astype(np.uint8)),
    }


def _output(queue: cl.CommandQueue, array: np.ndarray) -> buffers.HostOutput:
    output = buffers.HostOutput(queue, array)
    buffers.poison(queue, output.buffer, array.nbytes)
    return output


def _program(
    context: cl.Context, weighting: str, packed_positions: bool = True, **defines: int
) -> dict[str, cl.Kernel]:
    bounds = limits(context.devices[0])
    return kernels(
        context,
        "vertex_normals_clusters.cl",
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_TABLE=bounds.table,
        CLN_TRIANGLES=bounds.triangles,
        CLN_PACKED_POSITIONS=int(packed_positions),
        CLN_LANES=lanes(context.devices[0]),
        **defines,
    )


def rows_kernel(context: cl.Context, weighting: str, packed_positions: bool) -> cl.Kernel:
    """vertex_normals_rows: the cluster kernels' sums from the CSR alone."""
    return _program(context, weighting, packed_positions)["vertex_normals_rows"]


CLUSTER_ARGUMENTS = ("ranges", "table_offsets", "table", "triangle_offsets", "triangles", "entry_offsets", "entries")
"""The layout's buffers in the order the cluster kernels take them."""


def _cluster_arguments(layout: ClusterLayout) -> tuple[cl.Buffer, ...]:
    """The layout's buffers named by CLUSTER_ARGUMENTS, in that order."""
    return tuple(layout.buffers[name] for name in CLUSTER_ARGUMENTS)


def _points_read(queue: cl.CommandQueue, layout: ClusterLayout, positions: cl.Buffer, scratch, wait_for):
    """What the cluster kernels read the positions from: ``positions`` ((V *
    3) float32, caller order) and the layout's buffers (CLUSTER_ARGUMENTS),
    or, where ``layout.works_in_sequence`` (a scattered caller order), the
    positions brought to sequence order first, into ``scratch`` (one
    prefetched pass over the scattered rows instead of each kernel's own
    gather of them: 2.22M shuffled, ~3-4 ms faster), with the table's
    sequence indices (sequence_table).  Returns ``(points, arguments,
    events)``, the events the kernel must wait for."""
    arguments = _cluster_arguments(layout)
    if not layout.works_in_sequence:
        return positions, arguments, list(wait_for or [])
    nbytes = 12 * layout.n_vertices
    points = scratch("cluster_positions_in_sequence", nbytes)
    buffers.poison(queue, points, nbytes)
    b = layout.buffers
    gathered = row_order.enqueue_to_sequence(queue, positions, b["sequence"], points, layout.n_vertices, wait_for)
    arguments = tuple(sequence_table(queue, layout) if name == "table" else b[name] for name in CLUSTER_ARGUMENTS)
    return points, arguments, [gathered]


def _group_shape(device: cl.Device, layout: ClusterLayout) -> tuple[tuple[int], tuple[int]]:
    """The cluster kernels' (global size, local size) on ``device``: one
    work-group per cluster, of ``layout.group`` work-items (one per owned
    vertex), or in the CPU form triangles // 8, the fewest that take a
    group's terms in one pass (each work-item takes 8 triangles and 8
    vertices; fewer idle work-items a group measured ~3% faster in file
    order, ~9% with the vertices shuffled, than ``layout.group``)."""
    local = max(limits(device).triangles // 8, -(-layout.group // 8)) if lanes(device) == 8 else layout.group
    return (layout.n_clusters * local,), (local,)


def group_size(context: cl.Context, weighting: str) -> int:
    """Owned vertices per cluster on ``context``'s device: its limits'
    group, or the largest power of two the kernel and device allow below it."""
    device = context.devices[0]
    kernel = _program(context, weighting)["vertex_normals_clusters"]
    bounds = limits(device)
    size = buffers.fitting_local_size(kernel, device, bounds.group)
    if lanes(device) == 8 and 8 * size < bounds.triangles:  # the CPU form takes a group's terms in one pass
        needed = bounds.triangles // 8
        raise RuntimeError(f"the cluster kernels need {needed}+ work-items a group on a CPU; found {size}")
    return size


def enqueue_vertex_normals(
    queue: cl.CommandQueue,
    layout: ClusterLayout,
    positions: cl.Buffer,
    normals: cl.Buffer,
    magnitudes: cl.Buffer | None,
    *,
    weighting: str,
    scratch,
    wait_for=None,
) -> list[cl.Event]:
    """Enqueue the cluster kernels: ``positions`` (V * 3) float32 in, caller
    order, to ``normals`` (V * 3) float32, caller order (every row written),
    and ``magnitudes`` ((n_clusters,) uint32, at least 4 bytes; None: not
    written) each cluster's largest |coordinate| of its owned vertices as
    float bits (``largest_magnitude`` reads them).  ``scratch(name,
    nbytes)`` gives a kept read-write buffer (Workspace.scratch): the
    positions and the rows by sequence index where
    ``layout.works_in_sequence``.  Returns the events to wait for."""
    program = _program(queue.context, weighting)
    b = layout.buffers
    events = list(wait_for or [])
    done = []
    if layout.n_clusters:
        in_sequence = layout.works_in_sequence
        nbytes = 12 * layout.n_vertices
        rows = scratch("cluster_rows_in_sequence", nbytes) if in_sequence else normals
        if in_sequence:  # the listed vertices' sequence rows stay unwritten: their rows come after
            buffers.poison(queue, rows, nbytes)
        size, local = _group_shape(queue.device, layout)
        points, arguments, before = _points_read(queue, layout, positions, scratch, events)
        written = buffers.launch(
            program["vertex_normals_clusters"],
            queue,
            size,
            points,
            *arguments,
            np.int32(in_sequence),
            np.int32(layout.streams_rows),
            rows,
            magnitudes,
            local_size=local,
            wait_for=before or None,
        )
        if in_sequence:
            rank = sequence_rank(queue, layout)
            written = row_order.enqueue_restore(queue, rows, rank, normals, layout.n_vertices, [written])
            events = [written]  # the listed kernel's rows after the restore's
        done.append(written)
    if layout.n_listed:
        done.append(
            buffers.launch(
                program["vertex_normals_listed"],
                queue,
                layout.n_listed,
                positions,
                b["listed"],
                b["listed_offsets"],
                b["listed_faces"],
                b["listed_corners"],
                normals,
                np.int32(layout.n_listed),
                wait_for=events or None,
            )
        )
    return done or events


def largest_magnitude(layout: ClusterLayout, magnitudes: np.ndarray, positions: np.ndarray) -> float:
    """The largest |coordinate| of ``positions`` ((V, 3) float32, caller
    order; the array vertex_normals_clusters read), from that kernel's
    ``magnitudes`` ((n_clusters,) uint32) and the listed vertices' own rows,
    which no cluster owns: inf or NaN where a coordinate is not finite."""
    bits = int(magnitudes.max()) if len(magnitudes) else 0
    if layout.n_listed:
        bits = max(bits, int((positions[layout.listed].view(np.uint32) & 0x7FFFFFFF).max()))
    return float(np.uint32(bits).view(np.float32))  # the bits order: finite < inf < NaN


_made_lock = threading.Lock()


def _made_once(layout: ClusterLayout, name: str, make) -> cl.Buffer:
    """``layout.buffers[name]``, made once by ``make()`` (buffers.made_once)."""
    return buffers.made_once(layout.buffers, _made_lock, name, make)


def _sequence_connected(
    queue: cl.CommandQueue, program, layout: ClusterLayout, slot_links: cl.Buffer, n_vertices: int
) -> cl.Buffer:
    """The fan rule's connected bit of each vertex by sequence index, (V,)
    uint8 on the device, made once per layout."""

    def make() -> cl.Buffer:
        connected = buffers.new_buffer(queue.context, n_vertices)
        buffers.poison(queue, connected, n_vertices)
        arguments = (layout.buffers["sequence"], slot_links, connected, np.int32(n_vertices))
        buffers.launch(program["sequence_connected"], queue, n_vertices, *arguments).wait()
        return connected

    return _made_once(layout, "sequence_connected", make)


def sequence_rank(queue: cl.CommandQueue, layout: ClusterLayout) -> cl.Buffer:
    """Each vertex's sequence index, (V,) int32 on the device (kernel
    sequence_rank), made once per layout."""

    def make() -> cl.Buffer:
        n_vertices = layout.n_vertices
        program = _program(queue.context, "area", True, CLN_FAN=0)
        rank = buffers.new_buffer(queue.context, 4 * n_vertices)
        buffers.poison(queue, rank, 4 * n_vertices)
        arguments = (layout.buffers["sequence"], rank, np.int32(n_vertices))
        buffers.launch(program["sequence_rank"], queue, n_vertices, *arguments).wait()
        return rank

    return _made_once(layout, "rank", make)


def _ranks_of(queue: cl.CommandQueue, layout: ClusterLayout, name: str, vertices: cl.Buffer, n: int) -> cl.Buffer:
    """``layout.buffers[name]``: rank[vertices[i]] for the ``n`` int32 vertex
    ids of ``vertices``, each its sequence index (kernel rows_in_sequence),
    made once per layout."""
    rank = sequence_rank(queue, layout)

    def make() -> cl.Buffer:
        program = _program(queue.context, "area", True, CLN_FAN=0)
        ranks = buffers.new_buffer(queue.context, 4 * n)
        buffers.poison(queue, ranks, 4 * n)
        buffers.launch(program["rows_in_sequence"], queue, n, vertices, rank, ranks, np.int32(n)).wait()
        return ranks

    return _made_once(layout, name, make)


def sequence_table(queue: cl.CommandQueue, layout: ClusterLayout) -> cl.Buffer:
    """The layout's table by sequence index: each entry's vertex as its
    sequence index (rank[table]), int32 on the device, made once per layout,
    for the in-sequence route's cluster kernels, which read the positions
    brought to sequence order."""
    return _ranks_of(queue, layout, "sequence_table", layout.buffers["table"], layout.sizes["table"])


def corner_maps(queue: cl.CommandQueue, layout: ClusterLayout, row_vertex: cl.Buffer, n_rows: int):
    """What reads corner_normals_clusters' outputs (kinds and m by sequence
    index) needs, made once per layout: ``{"row_sequence": (3F,) int32, the
    sequence index of each output row's vertex (the scatter); "rank": (V,)
    int32, each vertex's sequence index (sequence_rank: the loop kernel,
    corner_kinds_listed); "sequence": (V,) int32, each index's vertex (the
    crease kernel)}``."""
    row_sequence = _ranks_of(queue, layout, "row_sequence", row_vertex, n_rows)
    return {"row_sequence": row_sequence, "rank": sequence_rank(queue, layout), "sequence": layout.buffers["sequence"]}


def enqueue_corner_stage(
    queue: cl.CommandQueue,
    topology: Topology,
    constants,
    positions: cl.Buffer,
    kinds: cl.Buffer,
    vertex_normals: cl.Buffer,
    *,
    weighting: str,
    rule: str,
    half_threshold_squared: np.float32,
    layout: ClusterLayout | None,
    scratch,
    magnitudes: cl.Buffer | None = None,
    wait_for=None,
) -> cl.Event:
    """Stage 1 of corner normals (corner_normals.py) on these kernels' terms,
    for a Topology without internal reordering: each vertex's kind and its
    smooth normal m, the bits of this module's vertex normals.  From
    ``layout`` when given, else from the CSR (corner_normals_rows).

    positions : (V * 3) float32, packed (caller order = internal order)
    kinds : (V,) uint8, vertex_normals : (V * 3) float32 (outputs): by
        vertex from the CSR, by sequence index from ``layout`` (whose
        corner_maps must have been made)
    magnitudes : with ``layout``, (n_clusters,) uint32 (output), as
        enqueue_vertex_normals writes it; None: not written
    scratch : ``scratch(name, nbytes)``, a kept read-write buffer
        (Workspace.scratch): the positions by sequence index where
        ``layout.works_in_sequence``
    Returns the last event."""
    program = _program(queue.context, weighting, True, CLN_FAN=int(rule == "fan"))
    links = (constants["slot_links"],) if rule == "fan" else ()
    if layout is None:
        n = topology.n_vertices
        return buffers.launch(
            program["corner_normals_rows"],
            queue,
            n,
            positions,
            constants["csr_offsets"],
            constants["csr_corners"],
            constants["slots"],
            constants["overflow_offsets"],
            constants["overflow"],
            *links,
            kinds,
            vertex_normals,
            half_threshold_squared,
            np.int32(n),
            wait_for=wait_for,
        )
    b = layout.buffers
    event = None
    if layout.n_clusters:
        size, local = _group_shape(queue.device, layout)
        points, arguments, before = _points_read(queue, layout, positions, scratch, wait_for)
        event = buffers.launch(
            program["corner_normals_clusters"],
            queue,
            size,
            points,
            *arguments,
            *((_sequence_connected(queue, program, layout, links[0], topology.n_vertices),) if links else ()),
            kinds,
            vertex_normals,
            magnitudes,
            half_threshold_squared,
            local_size=local,
            wait_for=before or None,
        )
    if layout.n_listed or event is None:
        event = buffers.launch(
            program["corner_kinds_listed"],
            queue,
            layout.n_listed,
            b["listed"],
            b["rank"],
            kinds,
            np.int32(layout.n_listed),
            wait_for=[event] if event is not None else wait_for,
        )
    return event
