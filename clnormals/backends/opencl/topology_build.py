"""OpenCL: a Topology's layouts built on the device (kernels/topology_build.cl)
instead of by the host's numpy pipeline of sorts.

A counting sort of the corners by vertex in face streams, as the one-shot
kernel streams (vertex_stream.stream_count): per-stream counts, their
per-vertex prefix, one host scan of the degrees, then a scatter that places
every corner in the CSR.  The cluster layout needs only each corner's slot
in its row (``corner_slots``): the same count, a pass adding the streams'
bases, no scatter.  The fused layout's slots and overflow rows are a
per-vertex pass over the CSR, made only when asked for (the fused kernel,
corner normals); the fan rule's edge adjacency is a per-vertex pass over
the slot pairs (connectivity looked up in ``topology.slot_reach``).  The
arrays are handed to the Topology (``set_vertex_layout``,
``set_fused_layout``, ``set_corner_links``), which would otherwise compute
the same ones itself.
Only on devices that run streams and share host memory (the kernels write
the host arrays in place, through buffers.HostOutput).
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from ...topology import SLOTS, Topology, slot_reach
from . import buffers
from .programs import kernels
from .vertex_stream import stream_count

_lock = threading.Lock()  # one build at a time: a Topology is built once, by whichever caller comes first


def can_build(device: cl.Device, topology: Topology) -> bool:
    """Whether ``device`` builds layouts (a CPU device sharing host memory)."""
    return stream_count(device, topology.n_vertices, 4) > 0


def exclusive_scan(counts: np.ndarray) -> np.ndarray:
    """(n + 1,) int32 exclusive prefix sums of the (n,) counts."""
    offsets = np.zeros(counts.size + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    return offsets


def _stream_counts(
    queue: cl.CommandQueue,
    program: dict[str, cl.Kernel],
    topology: Topology,
    faces: cl.Buffer,
    degrees: cl.Buffer,
    ranks: cl.Buffer | None = None,
):
    """The counting sort's first two passes, enqueued: each face stream's
    corners at each vertex (count_corners, or with ``ranks`` count_ranks,
    which also ranks them), then stream_bases (each stream's first slot at
    each vertex, and ``degrees``).  Returns ``(counts, streams, chunk,
    event)``; ``counts`` comes from buffers.spares ("corner_counts"): give
    it back once its readers complete."""
    context = queue.context
    n_vertices, n_faces = topology.n_vertices, topology.n_faces
    streams = stream_count(queue.device, n_vertices, 4)
    chunk = -(-n_faces // streams)
    counts = buffers.spares.take(context, "corner_counts", 4 * streams * n_vertices)
    zeroed = cl.enqueue_fill_buffer(queue, counts, np.int32(0), 0, max(4 * streams * n_vertices, 4))
    counted = buffers.launch(
        program["count_corners" if ranks is None else "count_ranks"],
        queue,
        (streams,),
        faces,
        counts,
        *(() if ranks is None else (ranks,)),
        np.int32(n_faces),
        np.int32(n_vertices),
        np.int32(chunk),
        local_size=(1,),
        wait_for=[zeroed],
    )
    based = buffers.launch(
        program["stream_bases"], queue, n_vertices, counts, degrees, np.int32(n_vertices), wait_for=[counted]
    )
    return counts, streams, chunk, based


def build_vertex_layout(queue: cl.CommandQueue, topology: Topology) -> None:
    """Compute ``topology``'s CSR and corner row slots on the device and
    hand them to it (no-op if it already has them)."""
    with _lock:
        if topology.has_vertex_layout:
            return
        context = queue.context
        faces = buffers.constant(context, topology.internal_faces)
        n_vertices, n_faces = topology.n_vertices, topology.n_faces
        program = _program(queue, n_vertices)
        degrees = _output(queue, np.empty(n_vertices, np.int32))
        counts, streams, chunk, based = _stream_counts(queue, program, topology, faces, degrees.buffer)
        offsets = exclusive_scan(degrees.fetch([based]))
        corners = _output(queue, np.empty(3 * n_faces, np.int32))
        corner_slots = _output(queue, np.empty(3 * n_faces, np.uint8))
        scattered = buffers.launch(
            program["scatter_corners"],
            queue,
            (streams,),
            faces,
            buffers.constant(context, offsets),
            counts,
            corners.buffer,
            corner_slots.buffer,
            np.int32(n_faces),
            np.int32(n_vertices),
            np.int32(chunk),
            local_size=(1,),
        )
        arrays = [output.fetch([scattered]) for output in (corners, corner_slots)]
        buffers.spares.give(context, {"corner_counts": counts})  # every kernel reading it has completed
        topology.set_vertex_layout(offsets, *arrays)


@dataclass
class CornerSlots:
    """Each vertex's degree and each corner's slot in its vertex's CSR row
    (the Topology's ``corner_slots``), without the rows themselves: what
    the cluster layout is built from (clusters.build).  Device buffers,
    valid once ``done`` completes."""

    degrees: cl.Buffer  # (V,) int, corners at each vertex
    slots: cl.Buffer  # (3F,) uchar, each corner's slot in its vertex's row, clipped at 255
    done: cl.Event
    spares: dict = field(default_factory=dict)  # from buffers.spares: give back once its readers complete


def corner_slots(queue: cl.CommandQueue, topology: Topology) -> CornerSlots:
    """``topology``'s CornerSlots on a device that builds layouts
    (``can_build``): the counting sort's count and base passes and a pass
    adding the bases to the later streams' ranks, but no scatter (it was
    ~90 ms of a cluster layout's ~560 at 2.22M vertices).  Enqueued, not
    waited for."""
    context = queue.context
    n_vertices, n_faces = topology.n_vertices, topology.n_faces
    program = _program(queue, n_vertices)
    slots = buffers.spares.take(context, "corner_slots", 3 * n_faces)
    degrees = buffers.new_buffer(context, 4 * n_vertices)
    buffers.poison(queue, slots, 3 * n_faces)
    buffers.poison(queue, degrees, 4 * n_vertices)
    faces = buffers.constant(context, topology.internal_faces)
    counts, _, chunk, done = _stream_counts(queue, program, topology, faces, degrees, ranks=slots)
    first = 3 * min(chunk, n_faces)  # the first corner past stream 0
    if first < 3 * n_faces:
        done = buffers.launch(
            program["stream_slots"],
            queue,
            3 * n_faces - first,
            faces,
            counts,
            slots,
            np.int32(first),
            np.int32(n_faces),
            np.int32(n_vertices),
            np.int32(chunk),
            wait_for=[done],
        )
    return CornerSlots(degrees, slots, done, spares={"corner_counts": counts, "corner_slots": slots})


def build_fused_layout(queue: cl.CommandQueue, topology: Topology) -> None:
    """Compute ``topology``'s fused layout (slots and overflow) on the
    device from its CSR (built first) and hand it over.  Apart from the CSR:
    the cluster layout and the rows kernel never read it, and its 48 B per
    vertex of slots took most of the counting sort's scatter."""
    build_vertex_layout(queue, topology)
    with _lock:
        if topology.has_fused_layout:
            return
        context = queue.context
        n_vertices = topology.n_vertices
        offsets = topology.csr_offsets
        overflow_offsets = exclusive_scan(np.maximum(np.diff(offsets) - SLOTS, 0))
        slots = _output(queue, np.empty((SLOTS * n_vertices, 2), np.int32))
        overflow = _output(queue, np.empty((int(overflow_offsets[-1]), 2), np.int32))
        if n_vertices:
            constant = functools.partial(buffers.constant, context)
            done = buffers.launch(
                _program(queue, n_vertices)["fused_slots"],
                queue,
                n_vertices,
                constant(topology.internal_faces),
                constant(offsets),
                constant(topology.csr_corners),
                constant(overflow_offsets),
                slots.buffer,
                overflow.buffer,
                np.int32(n_vertices),
            )
            slots.fetch([done])
            overflow.fetch([done])
        topology.set_fused_layout(slots.array, overflow_offsets, overflow.array)


def _program(queue: cl.CommandQueue, n_vertices: int) -> dict[str, cl.Kernel]:
    """topology_build.cl, with the stream count of a mesh of ``n_vertices``."""
    streams = stream_count(queue.device, n_vertices, 4)
    return kernels(queue.context, "topology_build.cl", CLN_STREAMS=streams, CLN_SLOTS=SLOTS)


def build_corner_links(queue: cl.CommandQueue, topology: Topology) -> None:
    """Compute ``topology.corner_links`` and ``slot_links`` on the device
    (after the fused layout they read) and hand them over."""
    build_fused_layout(queue, topology)
    with _lock:
        if topology.has_corner_links:
            return
        context = queue.context
        n_vertices = topology.n_vertices
        links = _output(queue, np.empty(3 * topology.n_faces, np.int32))
        slot_links = _output(queue, np.empty(n_vertices, np.int32))
        if n_vertices:
            program = _program(queue, n_vertices)  # the vertex layout's (same defines): no second build
            constant = functools.partial(buffers.constant, context)
            csr = (constant(topology.csr_offsets), constant(topology.csr_corners), constant(topology.slots))
            reach = constant(slot_reach())
            outputs = (links.buffer, slot_links.buffer)
            linked = buffers.launch(
                program["link_slots"], queue, n_vertices, *csr, reach, *outputs, np.int32(n_vertices)
            )
            listed = topology.overflow_vertices  # the vertices with more than SLOTS corners
            if listed.size:
                linked = buffers.launch(
                    program["link_corners"],
                    queue,
                    listed.size,
                    constant(listed),
                    *csr,
                    constant(topology.overflow_offsets),
                    constant(topology.overflow),
                    reach,
                    *outputs,
                    np.int32(listed.size),
                    np.int32(n_vertices),
                    wait_for=[linked],
                )
            links.fetch([linked])
            slot_links.fetch([linked])
        topology.set_corner_links(links.array, slot_links.array)


def _output(queue: cl.CommandQueue, array: np.ndarray) -> buffers.HostOutput:
    """A host array the kernels write (every element), poisoned first when
    the tests ask (buffers.POISON)."""
    output = buffers.HostOutput(queue, array)
    buffers.poison(queue, output.buffer, array.nbytes)
    return output
