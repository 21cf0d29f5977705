"""OpenCL: one-shot smooth vertex normals straight from the caller's faces
(kernels/vertex_normals_stream.cl), with no adjacency and no Topology.

A one-shot call throws its adjacency away, so building one (a sort of every
corner by vertex) costs more than the normals themselves.  Here a few
sequential streams over contiguous face ranges each add their corners'
weighted normals into their own accumulator (plain adds: nothing shared,
nothing atomic), and a per-vertex pass adds the accumulators in stream
order.  That suits devices whose work-groups run on CPU threads; on others
(GPUs) ``stream_count`` is 0 and the caller uses a Topology instead.

Measured on PoCL here (benchmarks/cold_path.py): ~0.6x VTK's
vtkTriangleMeshPointNormals filter at 2.22M vertices, where the Topology
route (adjacency built on the host) was ~4x.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pyopencl as cl

from ... import validate
from ...validate import WEIGHTINGS
from . import buffers
from .programs import kernels

MAX_STREAMS = 8
"""At most this many streams (each holds a (V, 3) float32 accumulator)."""

SCRATCH_BYTES = 256 << 20
"""Accumulators beyond this many bytes in all reduce the number of streams
(to one at ~22M vertices), never the mesh size."""


def stream_count(device: cl.Device, n_vertices: int, bytes_per_vertex: int = 12) -> int:
    """Streams for a mesh of ``n_vertices`` on ``device``, each with
    ``bytes_per_vertex`` of scratch per vertex: one per compute unit (a CPU
    thread on PoCL), within MAX_STREAMS and SCRATCH_BYTES; 0 on a device that
    is not a CPU sharing host memory, where one work-item per group would
    idle it.  (kernels/topology_build.cl streams the same way.)

    The count fixes the order of every sum, so it depends only on the device
    and V: the same input on the same device gives the same bits."""
    if not (buffers.is_cpu(device) and buffers.shares_host_memory(device)):
        return 0
    by_memory = SCRATCH_BYTES // max(bytes_per_vertex * n_vertices, 1)
    return max(1, min(device.max_compute_units, MAX_STREAMS, by_memory))


class _Accumulators:
    """One context's accumulator buffer, reused by every call (a fresh one
    measured ~100 ms of page faults at 2.22M vertices here); ``lock`` is held
    from enqueueing until the kernels that use it complete."""

    def __init__(self, context: cl.Context):
        self.context = context
        self.lock = threading.Lock()
        self._buffer: cl.Buffer | None = None

    def buffer(self, nbytes: int) -> cl.Buffer:
        if self._buffer is None or self._buffer.size < nbytes:
            self._buffer = None  # release the old one first
            self._buffer = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, max(nbytes, 16))
        return self._buffer


_accumulators: weakref.WeakKeyDictionary[cl.Context, _Accumulators] = weakref.WeakKeyDictionary()
_accumulators_lock = threading.Lock()


def _accumulators_of(context: cl.Context) -> _Accumulators:
    with _accumulators_lock:
        found = _accumulators.get(context)
        if found is None:
            found = _accumulators[context] = _Accumulators(context)
        return found


def vertex_normals_stream(
    vertices: np.ndarray, faces: np.ndarray, weighting: str, *, queue: cl.CommandQueue, out: np.ndarray | None = None
) -> np.ndarray:
    """Smooth vertex normals from raw faces, on a CPU OpenCL device.

    Parameters
    ----------
    vertices : (V, 3) float32 C-contiguous, validated
    faces : (F, 3) int32 or int64 C-contiguous (validate.face_array); the
        index range is checked by the kernel, on the way
    weighting : one of WEIGHTINGS
    out : (V, 3) float32 C-contiguous array to write, validated; or None

    Returns
    -------
    (V, 3) float32: unit rows, or (0, 0, 0) where no face contributes.

    Raises ValueError (validate.faces' message) if an index is outside
    [0, V), and ValueError if ``stream_count`` is 0 for this device.
    """
    n_vertices, n_faces = vertices.shape[0], faces.shape[0]
    result = np.empty((n_vertices, 3), np.float32) if out is None else out
    if n_vertices == 0:
        validate.faces(faces, 0)  # any face is out of range
        return result
    streams = stream_count(queue.device, n_vertices)
    if streams == 0:
        raise ValueError(
            f"method='stream' runs on CPU OpenCL devices only, not on {queue.device.name.strip()}; "
            "use method='auto' (a Topology and the gather kernel there)"
        )
    program = kernels(
        queue.context,
        "vertex_normals_stream.cl",
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_INDEX_IS_LONG=int(faces.dtype == np.int64),
        CLN_STREAMS=streams,
    )
    first_bad = np.empty(streams, np.int32)
    accumulators = _accumulators_of(queue.context)
    with accumulators.lock:
        sums_bytes = streams * 12 * n_vertices
        sums = accumulators.buffer(sums_bytes)
        positions, positions_ready = buffers.upload(queue, vertices)
        face_buffer, faces_ready = buffers.upload(queue, faces) if n_faces else (sums, None)
        zeroed = cl.enqueue_fill_buffer(queue, sums, np.float32(0), 0, sums_bytes)
        flags = buffers.HostOutput(queue, first_bad)
        output = buffers.HostOutput(queue, result)
        buffers.poison(queue, output.buffer, 12 * n_vertices)
        summed = buffers.launch(
            program["stream_sums"],
            queue,
            (streams,),
            positions,
            face_buffer,
            sums,
            flags.buffer,
            np.int32(n_faces),
            np.int32(n_vertices),
            np.int32(-(-n_faces // streams)),
            local_size=(1,),
            wait_for=[zeroed, *(positions_ready or ()), *(faces_ready or ())],
        )
        finished = buffers.launch(
            program["stream_finish"], queue, n_vertices, sums, output.buffer, np.int32(n_vertices), wait_for=[summed]
        )
        output.fetch([finished])  # after the flags' kernel too
        flags.fetch([summed])
    if int(first_bad.min()) < n_faces:
        validate.faces(faces, n_vertices)  # raises, naming the first bad face
        raise RuntimeError("the kernel flagged a face that validate.faces accepts")
    return result
