"""OpenCL: a Topology's layouts built on the device (kernels/topology_build.cl)
instead of by the host's numpy pipeline of sorts.

A counting sort of the corners by vertex in face streams, as the one-shot
kernel streams (vertex_stream.stream_count): per-stream counts, their
per-vertex prefix, one host scan of the degrees, then a scatter that places
every corner in the CSR, the fused layout's slots and the overflow rows at
once; the fan rule's edge adjacency is a per-corner pass over that CSR.  The
arrays are handed to the Topology (``set_vertex_layout``,
``set_corner_links``), which would otherwise compute the same ones itself.
Only on devices that run streams and share host memory: the kernels write
the host arrays in place.
"""

from __future__ import annotations

import threading

import numpy as np
import pyopencl as cl

from ...topology import SLOTS, Topology
from . import buffers
from .programs import kernels
from .vertex_stream import stream_count

_lock = threading.Lock()  # one build at a time: a Topology is built once, by whichever caller comes first


def _wrap(context: cl.Context, array: np.ndarray) -> cl.Buffer:
    """A buffer on the host array itself (devices here share host memory):
    read-write for a writeable array, read-only for a frozen one."""
    flags = cl.mem_flags.READ_WRITE if array.flags.writeable else cl.mem_flags.READ_ONLY
    if array.nbytes == 0:
        return cl.Buffer(context, flags, 16)
    return cl.Buffer(context, flags | cl.mem_flags.USE_HOST_PTR, hostbuf=array)


def can_build(device: cl.Device, topology: Topology) -> bool:
    """Whether ``device`` builds layouts (a CPU device sharing host memory)."""
    return stream_count(device, topology.n_vertices, 4) > 0


def _scan(counts: np.ndarray) -> np.ndarray:
    """(n + 1,) int32 exclusive prefix sums of the (n,) counts."""
    offsets = np.zeros(counts.size + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    return offsets


def build_vertex_layout(queue: cl.CommandQueue, topology: Topology) -> None:
    """Compute ``topology``'s CSR, corner ranks and fused layout on the
    device and hand them to it (no-op if it already has them)."""
    with _lock:
        if topology.has_vertex_layout:
            return
        context = queue.context
        faces = np.ascontiguousarray(topology.internal_faces).reshape(-1)
        n_vertices, n_faces = topology.n_vertices, topology.n_faces
        streams = stream_count(queue.device, n_vertices, 4)
        program = kernels(context, "topology_build.cl", CLN_STREAMS=streams, CLN_SLOTS=SLOTS)
        chunk = np.int32(-(-n_faces // streams))
        counts = np.zeros(streams * n_vertices, np.int32)
        degrees = np.empty(n_vertices, np.int32)
        slots = np.empty((SLOTS * n_vertices, 2), np.int32)  # every element set by stream_bases or scatter_corners
        face_buffer, count_buffer, slot_buffer = _wrap(context, faces), _wrap(context, counts), _wrap(context, slots)
        degree_buffer = _wrap(context, degrees)
        counted = buffers.launch(
            program["count_corners"],
            queue,
            (streams,),
            face_buffer,
            count_buffer,
            np.int32(n_faces),
            np.int32(n_vertices),
            chunk,
            local_size=(1,),
        )
        based = buffers.launch(
            program["stream_bases"],
            queue,
            n_vertices,
            count_buffer,
            degree_buffer,
            slot_buffer,
            np.int32(n_vertices),
            wait_for=[counted],
        )
        based.wait()
        _synchronize(queue, (count_buffer, counts), (degree_buffer, degrees))
        offsets = _scan(degrees)
        overflow_offsets = _scan(np.maximum(degrees - SLOTS, 0))
        corners = np.empty(3 * n_faces, np.int32)
        ranks = np.empty(3 * n_faces, np.int32)
        overflow = np.empty((int(overflow_offsets[-1]), 2), np.int32)
        outputs = [_wrap(context, array) for array in (corners, ranks, overflow)]
        scattered = buffers.launch(
            program["scatter_corners"],
            queue,
            (streams,),
            face_buffer,
            _wrap(context, offsets),
            _wrap(context, overflow_offsets),
            count_buffer,
            outputs[0],
            outputs[1],
            slot_buffer,
            outputs[2],
            np.int32(n_faces),
            np.int32(n_vertices),
            chunk,
            local_size=(1,),
        )
        scattered.wait()
        _synchronize(queue, (slot_buffer, slots), *zip(outputs, (corners, ranks, overflow), strict=True))
        topology.set_vertex_layout(offsets, corners, ranks, slots, overflow_offsets, overflow)


def build_corner_links(queue: cl.CommandQueue, topology: Topology) -> None:
    """Compute ``topology.corner_links`` and ``slot_links`` on the device
    (after the vertex layout they need) and hand them over."""
    build_vertex_layout(queue, topology)
    with _lock:
        if topology.has_corner_links:
            return
        context = queue.context
        n_vertices = topology.n_vertices
        links = np.empty(3 * topology.n_faces, np.int32)
        slot_links = np.empty(n_vertices, np.int32)
        if n_vertices:
            faces = np.ascontiguousarray(topology.internal_faces).reshape(-1)
            program = kernels(context, "topology_build.cl", CLN_STREAMS=1, CLN_SLOTS=SLOTS)
            outputs = (_wrap(context, links), _wrap(context, slot_links))
            buffers.launch(
                program["link_corners"],
                queue,
                n_vertices,
                _wrap(context, faces),
                _wrap(context, topology.csr_offsets),
                _wrap(context, topology.csr_corners),
                *outputs,
                np.int32(n_vertices),
            ).wait()
            _synchronize(queue, *zip(outputs, (links, slot_links), strict=True))
        topology.set_corner_links(links, slot_links)


def _synchronize(queue: cl.CommandQueue, *pairs) -> None:
    """Map and unmap each (buffer, host array) once: the OpenCL way of
    making what kernels wrote through USE_HOST_PTR final in the host array
    (PoCL writes it in place; a driver that maps through a copy copies)."""
    for buffer, array in pairs:
        if array.nbytes == 0:
            continue
        mapped, _ = cl.enqueue_map_buffer(
            queue, buffer, cl.map_flags.READ, 0, array.shape, array.dtype, is_blocking=True
        )
        if mapped.__array_interface__["data"][0] != array.__array_interface__["data"][0]:
            array[...] = mapped
        mapped.base.release(queue)
    queue.finish()
