"""OpenCL stage: smooth vertex normals, fused or face kernel + CSR gather."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ..topology import SLOTS, Topology
from ..validate import WEIGHTINGS
from . import buffers
from .device_topology import DeviceTopology
from .face_normals import enqueue_face_normals
from .programs import kernels

METHODS = ("fused", "gather")
"""``fused``: one kernel recomputes each face's cross product from vertex
pairs (no face buffer); ``gather``: the face_normals kernel, then a CSR
gather of its output.  Same definition, validated against the same
reference; ``fused`` measured faster on PoCL (see benchmarks/)."""


def _vertex_kernel(context: cl.Context, name: str, weighting: str, packed_positions: bool) -> cl.Kernel:
    return kernels(
        context,
        "vertex_normals.cl",
        ("vertex_normals_fused", "vertex_normals_overflow", "vertex_normals_gather"),
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_SLOTS=SLOTS,
        CLN_PACKED_POSITIONS=int(packed_positions),
    )[name]


def enqueue_vertex_normals(
    queue: cl.CommandQueue,
    device_topology: DeviceTopology,
    positions: cl.Buffer,
    normals: cl.Buffer,
    *,
    weighting: str,
    method: str,
    wait_for=None,
) -> list[cl.Event]:
    """Enqueue the kernels that turn ``positions`` into ``normals``.

    positions : (V * 3) float32 packed, caller order (device buffer)
    normals : (V * 3) float32 packed, caller order (device buffer, output)
    Returns the events to wait for.  The caller holds ``device_topology.lock``
    until they complete (scratch buffers are shared between calls).
    """
    topology = device_topology.topology
    n_vertices, n_faces = topology.n_vertices, topology.n_faces
    constant = device_topology.constant
    internal, packed, wait = device_topology.to_internal(queue, positions, wait_for)
    buffers.poison(queue, normals, 12 * n_vertices)
    internal_normals = device_topology.internal_output(queue, normals, 12)  # poisoned too when separate
    if method == "fused":
        kernel = _vertex_kernel(queue.context, "vertex_normals_fused", weighting, packed)
        event = buffers.launch(
            kernel,
            queue,
            n_vertices,
            internal,
            constant("slots"),
            constant("overflow_offsets"),
            internal_normals,
            np.int32(n_vertices),
            wait_for=wait,
        )
        n_overflow_vertices = len(topology.overflow_vertices)
        if n_overflow_vertices:
            kernel = _vertex_kernel(queue.context, "vertex_normals_overflow", weighting, packed)
            event = buffers.launch(
                kernel,
                queue,
                n_overflow_vertices,
                internal,
                constant("overflow_vertices"),
                constant("overflow_offsets"),
                constant("overflow"),
                internal_normals,
                np.int32(n_overflow_vertices),
                wait_for=[event],
            )
    elif method == "gather":
        face_normals = device_topology.scratch("face_normals", 12 * n_faces)
        face_areas = device_topology.scratch("face_areas", 4 * n_faces)
        corner_weights = device_topology.scratch("corner_weights", 12 * n_faces)
        event = enqueue_face_normals(
            queue,
            internal,
            constant("internal_faces"),
            n_faces,
            face_normals,
            face_areas,
            corner_weights,
            weighting=weighting,
            packed_positions=packed,
            wait_for=wait,
        )
        kernel = _vertex_kernel(queue.context, "vertex_normals_gather", weighting, packed)
        event = buffers.launch(
            kernel,
            queue,
            n_vertices,
            face_normals,
            face_areas,
            corner_weights,
            constant("csr_offsets"),
            constant("csr_corners"),
            internal_normals,
            np.int32(n_vertices),
            wait_for=[event],
        )
    else:
        raise ValueError(f"method must be one of {METHODS}; found {method!r}")
    return device_topology.from_internal(queue, internal_normals, normals, [event])


def vertex_normals(
    vertices: np.ndarray, topology: Topology, weighting: str, *, queue: cl.CommandQueue, method: str = "fused"
) -> np.ndarray:
    """Smooth vertex normals on OpenCL.

    Parameters
    ----------
    vertices : (V, 3) float32, validated, V == topology.n_vertices
    topology : Topology
    weighting : one of WEIGHTINGS

    Returns
    -------
    (V, 3) float32, caller order: unit rows, or (0, 0, 0) where no face contributes
    """
    n_vertices = topology.n_vertices
    if n_vertices == 0:
        return np.zeros((0, 3), np.float32)
    device_topology = DeviceTopology.of(topology, queue.context)
    with device_topology.lock:
        positions = buffers.upload(queue, vertices)
        result = buffers.HostResult(queue, (n_vertices, 3))
        events = enqueue_vertex_normals(
            queue, device_topology, positions, result.buffer, weighting=weighting, method=method
        )
        return result.fetch(events)
