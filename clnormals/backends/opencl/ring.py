"""OpenCL: smooth vertex normals over each vertex's one-ring in fan order
(kernels/vertex_normals_ring.cl; docs/algorithms.md, "The one-ring").

The one-ring layout is RING_SLOTS neighbour ids a vertex, column-major,
built once per Topology and context from its CSR by one device pass
(ring_build); the vertices it cannot hold are listed and summed from the
CSR by a second kernel.  Per call: one kernel (two with listed vertices),
32 B of ids a vertex, each neighbour's point read once.  It reads the
positions by vertex id, so it is fast where neighbours have near ids (a
mesh renumbered by ``reorder_mesh``) and slow where they lie far apart
(docs/performance.md, Vertex normals, "Fourteenth session").
``prefers_ring`` is the rule by which ``method="auto"`` takes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from ...topology import Topology
from ...validate import WEIGHTINGS
from . import buffers
from .context import pocl_llvm_major
from .programs import kernels

RING_SLOTS = 8
"""Neighbour ids a vertex (a fan of up to 7 faces).  At 2.22M vertices
(the bunny subdivided 3x, renumbered by RCM) 8 slots measured 11.75 ms a
call against 12.08 with 7.  On the bunny itself 12% of the vertices have 7
faces or more; with 8 slots 324 of 34,834 are listed."""


AUTO_MIN_VERTICES = 1 << 18
"""The fewest vertices for which ``method="auto"`` takes the one-ring
kernel (prefers_ring).  At the bunny (35k) it measured no faster host to
host than the cluster layout (1.27 against 1.20 ms: its second kernel, for
the listed vertices, costs another command), at 0.56M 4.62 against 5.85 ms
renumbered by RCM and 5.67 against 6.10 in file order."""

AUTO_FAR_IDS = 4096
AUTO_FAR_SHARE = 0.1
"""prefers_ring's test of near ids: fewer than AUTO_FAR_SHARE of the sampled
faces' edges join vertices more than AUTO_FAR_IDS ids apart.  The bunny
subdivided 3x (2.22M): after reorder_mesh RCM 0.000 of them, Morton 0.019,
sorted along x 0.009 (the one-ring kernel 15.4 / 18.6 / 21.9 ms against the
cluster layout's 21.3 / 19.6 / 26.4); in file order 0.55 (a tie, 20.9
against 21.4) and shuffled 0.99 (57.6 against 32.0)."""

AUTO_WEIGHTINGS = ("uniform", "area")
"""The weightings for which ``method="auto"`` takes the one-ring kernel.
At 2.22M after reorder_mesh RCM, paired (11 rounds): area 14.45 ms against
the cluster layout's 20.12, uniform 18.45 against 20.31 (faster in every
round), max 22.55 against 22.84 (55%), angle 27.58 against 26.24 (in none):
the weighted corners' arithmetic, once a corner here, outweighs the ids."""

AUTO_SAMPLE_FACES = 1 << 16
"""How many faces prefers_ring samples, evenly spaced (a fixed choice: the
same Topology always gives the same answer, so "auto" the same bits)."""


def measured_fast_on(device: cl.Device) -> bool:
    """Whether ``device`` is one where the one-ring kernel was measured faster
    than the cluster layout: PoCL's CPU device built on LLVM 14 (PyPI's PoCL
    3.0) or LLVM 15 (Debian 12's PoCL 3.1), whose work-item loop vectorizer
    widens it ("vectorized loop (vectorization width: 8)" with
    POCL_VECTORIZER_REMARKS=1; clnormals.h loads the positions in the form
    each of the two vectorizes).  At 2.22M vertices after RCM, paired in one
    process (11 rounds): area 14.64 ms against 20.40 on 3.0, 17.75 against
    20.41 on 3.1; uniform 18.99 / 20.51 and 19.72 / 20.61.  Before that form,
    PoCL 3.1 reported "loop not vectorized" for it and ran it in 27.5-29.0
    ms.  Other devices (GPUs among them) are not measured: the cluster layout
    stays theirs."""
    is_cpu = bool(device.type & cl.device_type.CPU)
    return is_cpu and pocl_llvm_major(device.platform) in (14, 15)


def prefers_ring(topology: Topology, weighting: str, device: cl.Device) -> bool:
    """For ``method="auto"``: whether ``topology``'s vertex normals with
    ``weighting`` run on the one-ring layout on ``device`` rather than the
    cluster layout.  Only for AUTO_WEIGHTINGS, on a device measured_fast_on,
    with at least AUTO_MIN_VERTICES vertices, without internal reordering
    (whose passes to and from the internal order cost more than the kernel
    saves: 26.4 ms at 2.22M against 21.8 for the cluster layout, 40.8 before
    the float4 rows were read as floats), and where
    the faces' vertex ids are near each other (has_near_ids).  A function of
    the Topology, the weighting and the device alone."""
    return weighting in AUTO_WEIGHTINGS and measured_fast_on(device) and has_near_ids(topology)


def has_near_ids(topology: Topology) -> bool:
    """prefers_ring's test of the Topology: at least AUTO_MIN_VERTICES
    vertices, no internal reordering, and AUTO_FAR_SHARE."""
    if topology.n_vertices < AUTO_MIN_VERTICES or topology.is_reordered or topology.n_faces == 0:
        return False
    faces = topology.faces[:: max(1, topology.n_faces // AUTO_SAMPLE_FACES)].astype(np.int64)
    spans = np.abs(faces - np.roll(faces, 1, axis=1))
    return float(np.mean(spans > AUTO_FAR_IDS)) < AUTO_FAR_SHARE


@dataclass(frozen=True)
class RingLayout:
    """A Topology's one-ring layout on one context (device buffers).

    ring : (RING_SLOTS * V) int32, slot s of vertex v at s * V + v (internal ids)
    listed : (n_listed,) int32, the internal ids of the vertices summed from
        the CSR instead (at least a 16-byte buffer)
    """

    ring: cl.Buffer
    listed: cl.Buffer
    n_listed: int


def _program(context: cl.Context, **defines: int) -> dict[str, cl.Kernel]:
    return kernels(context, "vertex_normals_ring.cl", CLN_RING=RING_SLOTS, **defines)


def build(queue: cl.CommandQueue, constants) -> RingLayout:
    """The one-ring layout of ``constants`` (a TopologyConstants) on
    ``queue``'s context; waits for its kernel."""
    context = queue.context
    n_vertices = constants.topology.n_vertices
    ring = cl.Buffer(context, cl.mem_flags.READ_WRITE, max(16, 4 * RING_SLOTS * n_vertices))
    buffers.poison(queue, ring, 4 * RING_SLOTS * n_vertices)
    flags = buffers.HostOutput(queue, np.empty(n_vertices, np.uint8))
    buffers.poison(queue, flags.buffer, n_vertices)
    built = buffers.launch(
        _program(context)["ring_build"],
        queue,
        n_vertices,
        constants["csr_offsets"],
        constants["csr_corners"],
        constants["internal_faces"],
        ring,
        flags.buffer,
        np.int32(n_vertices),
    )
    listed = np.flatnonzero(flags.fetch([built])).astype(np.int32)
    return RingLayout(ring, buffers.constant(context, listed), len(listed))


def enqueue_vertex_normals(
    queue: cl.CommandQueue,
    layout: RingLayout,
    constants,
    positions: cl.Buffer,
    packed_positions: bool,
    normals: cl.Buffer,
    *,
    weighting: str,
    wait_for=None,
) -> cl.Event:
    """Enqueue the one-ring kernels: ``positions`` (internal order, packed
    (V * 3) float32 or (V,) float4 per ``packed_positions``) to ``normals``
    ((V * 3) float32, internal order, every row written).  Returns the last
    event."""
    n_vertices = constants.topology.n_vertices
    program = _program(
        queue.context, CLN_WEIGHTING=WEIGHTINGS.index(weighting), CLN_PACKED_POSITIONS=int(packed_positions)
    )
    event = buffers.launch(
        program["vertex_normals_ring"],
        queue,
        n_vertices,
        positions,
        layout.ring,
        normals,
        np.int32(n_vertices),
        wait_for=wait_for,
    )
    if layout.n_listed:
        event = buffers.launch(
            program["vertex_normals_ring_listed"],
            queue,
            layout.n_listed,
            positions,
            layout.listed,
            constants["csr_offsets"],
            constants["csr_corners"],
            constants["internal_faces"],
            normals,
            np.int32(layout.n_listed),
            wait_for=[event],
        )
    return event
