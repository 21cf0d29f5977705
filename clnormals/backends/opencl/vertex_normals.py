"""OpenCL: smooth vertex normals, fused or face kernel + CSR gather
(kernels/vertex_normals.cl, kernels/face_normals.cl)."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ...topology import SLOTS, Topology
from ...validate import WEIGHTINGS
from . import buffers, clusters, range_check, ring
from .device_topology import Workspace, compute_once, constants_of
from .face_normals import corner_weight_arguments, enqueue_face_normals
from .programs import kernels


def _kernel(context: cl.Context, name: str, weighting: str, packed_positions: bool) -> cl.Kernel:
    return kernels(
        context,
        "vertex_normals.cl",
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_SLOTS=SLOTS,
        CLN_PACKED_POSITIONS=int(packed_positions),
    )[name]


def enqueue_vertex_normals(
    queue: cl.CommandQueue,
    workspace: Workspace,
    positions: cl.Buffer,
    normals: cl.Buffer,
    *,
    weighting: str,
    method: str,
    check_range: bool = False,
    wait_for=None,
) -> list[cl.Event]:
    """Enqueue the kernels that turn ``positions`` into ``normals``.

    positions : (V * 3) float32 packed, caller order (device buffer)
    normals : (V * 3) float32 packed, caller order (device buffer, output)
    method : "clusters" (the cluster layout, TopologyConstants.build_clusters;
        "rows" where none is built yet), "rows" (the same sums, the same
        bits, from the CSR alone), "ring" (each vertex's one-ring, ring.py),
        "fused" (one kernel over per-vertex face pairs) or "gather" (the
        face kernel, then a CSR gather)
    check_range : with "clusters", also write the workspace's
        cluster_magnitudes (range_check.compute_checked reads them)
    Returns the events to wait for.  The caller holds ``workspace.lock``
    until they complete.
    """
    topology = workspace.topology
    n_vertices, n_faces = topology.n_vertices, topology.n_faces
    constants = workspace.constants
    layout = constants.clusters()
    if method == "clusters" and layout is None:
        method = "rows"  # no layout from positions of no extent (clusters.build): the same bits without one
    if method == "clusters":
        buffers.poison(queue, normals, 12 * n_vertices)
        return clusters.enqueue_vertex_normals(
            queue,
            layout,
            positions,
            normals,
            workspace.cluster_magnitudes(queue) if check_range else None,
            weighting=weighting,
            scratch=workspace.scratch,
            wait_for=wait_for,
        )
    internal, packed, wait = workspace.to_internal(queue, positions, wait_for)
    buffers.poison(queue, normals, 12 * n_vertices)
    internal_normals = workspace.internal_output(queue, normals, 12)  # poisoned too when separate
    if method == "fused":
        event = buffers.launch(
            _kernel(queue.context, "vertex_normals_fused", weighting, packed),
            queue,
            n_vertices,
            internal,
            constants["slots"],
            constants["overflow_offsets"],
            internal_normals,
            np.int32(n_vertices),
            wait_for=wait,
        )
        n_overflow_vertices = len(topology.overflow_vertices)
        if n_overflow_vertices:
            event = buffers.launch(
                _kernel(queue.context, "vertex_normals_overflow", weighting, packed),
                queue,
                n_overflow_vertices,
                internal,
                constants["overflow_vertices"],
                constants["overflow_offsets"],
                constants["overflow"],
                internal_normals,
                np.int32(n_overflow_vertices),
                wait_for=[event],
            )
    elif method == "ring":
        event = ring.enqueue_vertex_normals(
            queue,
            constants.ring(queue),
            constants,
            internal,
            packed,
            internal_normals,
            weighting=weighting,
            wait_for=wait,
        )
    elif method == "rows":
        event = buffers.launch(
            clusters.rows_kernel(queue.context, weighting, packed),
            queue,
            n_vertices,
            internal,
            constants["csr_offsets"],
            constants["csr_corners"],
            constants["internal_faces"],
            internal_normals,
            np.int32(n_vertices),
            wait_for=wait,
        )
    elif method == "gather":
        face_normals = workspace.scratch("face_normals", 12 * n_faces)
        face_areas = workspace.scratch("face_areas", 4 * n_faces)
        weighted = weighting in ("angle", "max")
        corner_weights = workspace.scratch("corner_weights", 12 * n_faces) if weighted else None
        event = enqueue_face_normals(
            queue,
            internal,
            constants["internal_faces"],
            n_faces,
            face_normals,
            face_areas,
            corner_weights,
            weighting=weighting,
            packed_positions=packed,
            wait_for=wait,
        )
        event = buffers.launch(
            _kernel(queue.context, "vertex_normals_gather", weighting, packed),
            queue,
            n_vertices,
            face_normals,
            face_areas,
            *corner_weight_arguments(weighting, corner_weights),
            constants["csr_offsets"],
            constants["csr_corners"],
            internal_normals,
            np.int32(n_vertices),
            wait_for=[event],
        )
    else:
        raise ValueError(f"method must be 'clusters', 'rows', 'ring', 'fused' or 'gather'; found {method!r}")
    return workspace.from_internal(queue, internal_normals, normals, [event])


def vertex_normals_unchecked(
    vertices: np.ndarray,
    topology: Topology,
    weighting: str,
    *,
    method: str,
    queue: cl.CommandQueue,
    out: np.ndarray,
) -> np.ndarray | None:
    """vertex_normals of float32 positions whose range the caller has not
    checked: the cluster kernel checks it as it reads them (each cluster's
    largest |coordinate|), instead of the host's pass over the positions
    before the kernels (docs/performance.md, "The range check on the device").

    Runs only where ``method`` is "clusters" or "auto" and
    range_check.checkable_layout gives a layout, and not for an "auto" that
    takes the one-ring kernel (TopologyConstants.prefers_ring); returns None
    otherwise.
    Also returns None, with ``out`` written, where a position is not finite
    or the largest is outside validate.SAFE_MAGNITUDE: the caller then
    validates them as usual (and raises, or scales them and calls
    vertex_normals).  Where it returns the normals, they have the bits
    vertex_normals gives the same positions.

    vertices : (V, 3) float32 C-contiguous, V == topology.n_vertices
    out : (V, 3) float32 C-contiguous, validated (sharing no memory with vertices)
    """
    layout = range_check.checkable_layout(topology, queue.context)
    if method not in ("auto", "clusters") or layout is None:
        return None
    if method == "auto" and constants_of(topology, queue.context).prefers_ring(weighting):
        return None  # "auto" runs the one-ring kernel on this Topology, whose positions the host checks

    def enqueue(workspace, positions, normals, wait_for):
        return enqueue_vertex_normals(
            queue,
            workspace,
            positions,
            normals,
            weighting=weighting,
            method="clusters",
            check_range=True,
            wait_for=wait_for,
        )

    return out if range_check.compute_checked(queue, topology, layout, vertices, out, enqueue) else None


def vertex_normals(
    vertices: np.ndarray,
    topology: Topology,
    weighting: str,
    *,
    method: str,
    queue: cl.CommandQueue,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Smooth vertex normals on OpenCL.

    Parameters
    ----------
    vertices : (V, 3) float32, validated, V == topology.n_vertices
    topology : Topology
    weighting : one of WEIGHTINGS
    method : "clusters", "ring", "fused" or "gather"; "auto": "ring" where
        ring.prefers_ring (area or uniform weighting on a large Topology
        whose faces join near ids), else
        "clusters" from the second such call with ``topology`` on this
        context on (its layout is built then), before that "rows", which
        gives the same bits without a layout; "stream" is vertex_stream's
    out : (V, 3) float32 C-contiguous array to write, validated; or None

    Returns
    -------
    (V, 3) float32, caller order: unit rows, or (0, 0, 0) where no face contributes
    """
    n_vertices = topology.n_vertices
    result = np.empty((n_vertices, 3), np.float32) if out is None else out
    if n_vertices == 0:
        return result
    constants = constants_of(topology, queue.context)
    if method == "auto":
        method = constants.steady_method(weighting)
        if method == "clusters" and not constants.prefers_clusters():
            method = "rows"  # the same bits, no layout yet
    if method == "clusters":
        constants.build_clusters(queue, vertices, weighting)

    def enqueue(workspace, positions, normals, wait_for):
        return enqueue_vertex_normals(
            queue, workspace, positions, normals, weighting=weighting, method=method, wait_for=wait_for
        )

    return compute_once(queue, topology, vertices, result, enqueue)
