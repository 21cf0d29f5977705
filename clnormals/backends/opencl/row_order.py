"""OpenCL: per-vertex rows from an internal order back to the caller's
(kernels/restore_order.cl), for a reordered Topology's outputs and for the
cluster kernels' rows written by sequence index (clusters.in_sequence_pays),
and the other way, the caller's positions to that sequence before them."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from . import buffers
from .programs import kernels

RESTORE_SPAN_CPU = 16
"""Caller rows per work-item of restore_order on a CPU (1 elsewhere): with
its prefetch 32 rows ahead, 16 a work-item took ~9.5 ms at 2.22M shuffled
vertices, one a work-item ~10-12."""


def enqueue_restore(
    queue: cl.CommandQueue, internal: cl.Buffer, rank: cl.Buffer, caller: cl.Buffer, n_vertices: int, wait_for=None
) -> cl.Event:
    """Enqueue caller[v] = internal[rank[v]] for the (V * 3) float32 rows of
    ``n_vertices`` vertices; ``rank`` (V,) int32 is a permutation of [0, V)."""
    cpu = buffers.is_cpu(queue.device)
    kernel = kernels(queue.context, "restore_order.cl", CLN_PREFETCH=int(cpu))["restore_order"]
    span = RESTORE_SPAN_CPU if cpu else 1
    return buffers.launch(
        kernel,
        queue,
        -(-n_vertices // span),
        internal,
        rank,
        caller,
        np.int32(span),
        np.int32(n_vertices),
        wait_for=wait_for,
    )


def enqueue_to_sequence(
    queue: cl.CommandQueue,
    caller: cl.Buffer,
    sequence: cl.Buffer,
    internal: cl.Buffer,
    n_vertices: int,
    wait_for=None,
) -> cl.Event:
    """Enqueue internal[i] = caller[sequence[i]]: the (V * 3) float32 rows
    of ``n_vertices`` vertices brought from the caller's order to an
    internal one (``sequence`` (V,) int32, each internal index's caller
    vertex, a permutation of [0, V)); the same gather as enqueue_restore,
    the other way round."""
    return enqueue_restore(queue, caller, sequence, internal, n_vertices, wait_for)
