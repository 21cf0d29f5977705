"""OpenCL: crease-aware corner normals, cone or fan rule.

Stages (kernels/corner_normals.cl): each vertex's smooth normal m and its
kind (every corner gets m, per-slot sums, or the loop kernel), from the
cluster layout's terms (clusters.enqueue_corner_stage: the vertex normals'
bits; a Topology's first call from its CSR, the same bits) or, for a
reordered Topology, from the fused kernel; a scatter of m to every corner
in output order; then the exact pairwise rule at the other vertices and a
loop kernel for the vertices with more than SLOTS corners, each
overwriting its vertices' rows."""

from __future__ import annotations

import math

import numpy as np
import pyopencl as cl

from ...topology import SLOTS, Topology
from ...validate import WEIGHTINGS
from . import buffers, clusters, range_check
from .device_topology import Workspace, compute_once, constants_of
from .programs import kernels


def threshold(crease_angle: float) -> np.float32:
    """The seed's epsilon, cos(crease_angle), as the kernels compare it."""
    return np.float32(math.cos(math.radians(crease_angle)))


def _kernel(
    context: cl.Context, name: str, weighting: str, rule: str, packed: bool, faces_reordered: bool
) -> cl.Kernel:
    return kernels(
        context,
        "corner_normals.cl",
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_PACKED_POSITIONS=int(packed),
        CLN_SLOTS=SLOTS,
        CLN_FAN=int(rule == "fan"),
        CLN_FACE_ORDER=int(faces_reordered),
        CLN_PREFETCH=int(buffers.is_cpu(context.devices[0])),
    )[name]


HALF_ANGLE_MARGIN = 1e-5
"""Radians taken off half the crease angle in the kernels' shortcut test
(see corner_normals_fused in kernels/corner_normals.cl)."""


CREASE_SPAN_CPU = 64
"""Vertices each work-item of corner_normals_crease looks through on a CPU
(1 elsewhere): ~1% of them need it, and one work-item per vertex took
6-8 ms at 2.22M vertices here, mostly returning at once."""


SCATTER_QUADS_CPU = 1024
"""Groups of four output rows each work-item of corner_normals_scatter
writes on a CPU (1 elsewhere): its streaming stores end with one sfence a
work-item, which at 64 groups (256 rows) a work-item cost more than the
stores saved (2.22M vertices, an Intel Xeon: +0.6 ms against -3.2 at 1,024)."""


def scatter_quads(device: cl.Device) -> int:
    """corner_normals_scatter's groups of four rows per work-item on ``device``."""
    return SCATTER_QUADS_CPU if buffers.is_cpu(device) else 1


def crease_span(device: cl.Device) -> int:
    """corner_normals_crease's vertices per work-item on ``device``."""
    return CREASE_SPAN_CPU if buffers.is_cpu(device) else 1


def half_threshold_squared(crease_angle: float) -> np.float32:
    """cos(crease_angle / 2 - HALF_ANGLE_MARGIN) ** 2, or 4 (a test no
    normal passes) when that angle is <= 0."""
    half = math.radians(crease_angle) / 2 - HALF_ANGLE_MARGIN
    return np.float32(math.cos(half) ** 2 if half > 0 else 4.0)


def enqueue_corner_normals(
    queue: cl.CommandQueue,
    workspace: Workspace,
    positions: cl.Buffer,
    normals: cl.Buffer,
    *,
    crease_angle: float,
    weighting: str,
    rule: str,
    check_range: bool = False,
    wait_for=None,
) -> list[cl.Event]:
    """Enqueue the kernels that turn ``positions`` into corner ``normals``.

    positions : (V * 3) float32 packed, caller vertex order (device buffer)
    normals : (F * 3 * 3) float32 (device buffer, output): row f * 3 + k for
        corner k of caller face f
    check_range : where stage 1 runs on the cluster layout, also write the
        workspace's cluster_magnitudes (range_check.compute_checked reads them)
    Returns the events to wait for.  The caller holds ``workspace.lock``
    until they complete.
    """
    topology = workspace.topology
    n_vertices, n_rows = topology.n_vertices, 3 * topology.n_faces
    constants, scratch = workspace.constants, workspace.scratch
    internal, packed, wait = workspace.to_internal(queue, positions, wait_for)
    faces_reordered = topology.faces_reordered
    kinds = scratch("corner_kinds", n_vertices)
    buffers.poison(queue, normals, 12 * n_rows)

    def kernel(name: str) -> cl.Kernel:
        return _kernel(queue.context, name, weighting, rule, packed, faces_reordered)

    # the fan rule's edge adjacency: a kernel parameter of the fan rule only
    # (the cone rule reads none, and its Topology never builds it)
    slot_links = (constants["slot_links"],) if rule == "fan" else ()
    row_vertex = constants["row_vertex"]  # the vertex of each output row whose m it takes
    by_sequence = None  # (sequence, rank) when stage 1 leaves its outputs by sequence index
    vertex_normals = scratch("corner_vertex_normals", 12 * n_vertices)
    buffers.poison(queue, vertex_normals, 12 * n_vertices)
    if workspace.reordered:  # the cluster kernels read and write caller ids: the fused stage here
        stage1 = buffers.launch(
            kernel("corner_normals_fused"),
            queue,
            n_vertices,
            internal,
            constants["slots"],
            constants["overflow_offsets"],
            *slot_links,
            kinds,
            vertex_normals,
            half_threshold_squared(crease_angle),
            np.int32(n_vertices),
            wait_for=wait,
        )
    else:  # the vertex-normal kernels' terms: smooth corners get vertex_normals' bits
        layout = constants.clusters()
        if layout is not None:  # kinds and m by sequence index
            maps = clusters.corner_maps(queue, layout, row_vertex, n_rows)
            row_vertex, by_sequence = maps["row_sequence"], (maps["sequence"], maps["rank"])
        stage1 = clusters.enqueue_corner_stage(
            queue,
            topology,
            constants,
            internal,
            kinds,
            vertex_normals,
            weighting=weighting,
            rule=rule,
            half_threshold_squared=half_threshold_squared(crease_angle),
            layout=layout,
            scratch=scratch,
            magnitudes=workspace.cluster_magnitudes(queue) if check_range and layout is not None else None,
            wait_for=wait,
        )
    # m to every row, then the rows of the other vertices overwritten
    quads = scatter_quads(queue.device)
    items = -(-n_rows // (4 * quads))
    # with many rows a work-item, one work-item a group: in groups of 64 the
    # bunny's 51 work-items were one group, on one of PoCL's threads (0.20 ms
    # of 2.5 slower, paired)
    scattered = buffers.launch(
        kernel("corner_normals_scatter"),
        queue,
        (max(items, 1),) if quads > 1 else items,
        row_vertex,
        vertex_normals,
        normals,
        np.int32(n_rows),
        np.int32(quads),
        local_size=(1,) if quads > 1 else None,
        wait_for=[stage1],
    )
    span = crease_span(queue.device)
    event = buffers.launch(
        kernel("corner_normals_crease"),
        queue,
        -(-n_vertices // span),
        internal,
        constants["slots"],
        *slot_links,
        constants["csr_offsets"],
        constants["csr_corners"],
        constants["face_order"],
        kinds,
        by_sequence[0] if by_sequence else row_vertex,  # an int buffer, unread without by_sequence
        np.int32(by_sequence is not None),
        normals,
        threshold(crease_angle),
        np.int32(SLOTS),
        np.int32(span),
        np.int32(n_vertices),
        wait_for=[scattered],
    )
    n_listed = len(topology.overflow_vertices)
    if n_listed:
        fan_arrays = (constants["corner_links"], _listed_one_fan(queue, constants, kernel)) if rule == "fan" else ()
        event = buffers.launch(
            kernel("corner_normals_loop"),
            queue,
            n_listed,
            internal,
            constants["internal_faces"],
            constants["csr_offsets"],
            constants["csr_corners"],
            *fan_arrays,  # the fan rule's edge adjacency and one-fan bits
            constants["face_order"],
            constants["overflow_vertices"],
            kinds,
            by_sequence[1] if by_sequence else row_vertex,  # unread without by_sequence
            np.int32(by_sequence is not None),
            normals,
            threshold(crease_angle),
            np.int32(n_listed),
            wait_for=[event],
        )
    return [event]


def _listed_one_fan(queue: cl.CommandQueue, constants, kernel) -> cl.Buffer:
    """(n_listed,) uint8 on the device: whether the corners of each vertex
    of ``topology.overflow_vertices`` form one fan (kernel listed_one_fan,
    from ``kernel(name)``, the fan rule's program), made once per Topology
    and context."""

    def make() -> cl.Buffer:
        topology = constants.topology
        n_listed = len(topology.overflow_vertices)
        one_fan = buffers.new_buffer(queue.context, max(n_listed, 1))
        buffers.poison(queue, one_fan, n_listed)
        arguments = (constants["overflow_vertices"], constants["csr_offsets"], constants["csr_corners"])
        arguments += (constants["corner_links"], one_fan, np.int32(n_listed))
        buffers.launch(kernel("listed_one_fan"), queue, n_listed, *arguments).wait()
        return one_fan

    return constants.derived("listed_one_fan", make)


def corner_normals(
    vertices: np.ndarray,
    topology: Topology,
    crease_angle: float,
    weighting: str,
    rule: str,
    *,
    queue: cl.CommandQueue,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Crease-aware corner normals on OpenCL.

    Parameters
    ----------
    vertices : (V, 3) float32, validated, V == topology.n_vertices
    topology : Topology
    crease_angle : degrees in [0, 180]
    weighting : one of WEIGHTINGS
    rule : "cone" or "fan"
    out : (F, 3, 3) float32 C-contiguous array to write into, validated; or None

    Returns
    -------
    (F, 3, 3) float32, caller face order: unit rows, or (0, 0, 0) where the sum is zero
    """
    n_faces = topology.n_faces
    result = np.empty((n_faces, 3, 3), np.float32) if out is None else out
    if n_faces == 0:
        return result

    constants = constants_of(topology, queue.context)
    if not topology.is_reordered and constants.prefers_clusters():
        constants.build_clusters(queue, vertices, weighting)  # from the second call: stage 1 on the layout

    return compute_once(queue, topology, vertices, result, _enqueue(queue, crease_angle, weighting, rule))


def _enqueue(queue: cl.CommandQueue, crease_angle: float, weighting: str, rule: str, *, check_range=False):
    """compute_once's ``enqueue(workspace, positions, normals, wait_for)`` for these options."""

    def enqueue(workspace, positions, normals, wait_for):
        options = {"crease_angle": crease_angle, "weighting": weighting, "rule": rule, "check_range": check_range}
        return enqueue_corner_normals(queue, workspace, positions, normals, wait_for=wait_for, **options)

    return enqueue


def corner_normals_unchecked(
    vertices: np.ndarray,
    topology: Topology,
    crease_angle: float,
    weighting: str,
    rule: str,
    *,
    queue: cl.CommandQueue,
    out: np.ndarray,
) -> np.ndarray | None:
    """corner_normals of float32 positions whose range the caller has not
    checked, as vertex_normals.vertex_normals_unchecked: stage 1 on the
    cluster layout checks it as it reads them.  Runs only for a Topology
    without internal reordering (whose stage 1 runs on the layout) and with
    faces, where range_check.checkable_layout gives a layout; returns None
    otherwise, and None with ``out`` written where the check fails.

    vertices : (V, 3) float32 C-contiguous, V == topology.n_vertices
    out : (F, 3, 3) float32 C-contiguous, validated (sharing no memory with vertices)
    """
    layout = range_check.checkable_layout(topology, queue.context)
    if layout is None or topology.is_reordered or topology.n_faces == 0:
        return None

    enqueue = _enqueue(queue, crease_angle, weighting, rule, check_range=True)
    return out if range_check.compute_checked(queue, topology, layout, vertices, out, enqueue) else None
