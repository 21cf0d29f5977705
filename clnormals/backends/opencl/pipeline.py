"""OpenCL frames for NormalsPipeline: two slots used in turn, so that one
frame's upload and the host's next frame overlap the previous kernels.

A frame's positions are copied into its slot's staging array (on a device
that shares host memory, PoCL, the kernels read that array in place;
elsewhere a non-blocking upload follows), its kernels are enqueued, and its
result is handed back through ``buffers.HostOutput`` (on a shared-memory
device the kernels write the caller's array in place and a non-blocking map
makes it visible).  Nothing waits except a frame that reuses a slot, which
waits for the frame two before it, and ``result()``, which waits for its own
frame only.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pyopencl.array as cl_array

from ... import validate
from ...grid import Grid
from ...topology import Topology
from . import buffers
from .context import default_queue
from .corner_normals import enqueue_corner_normals
from .device_topology import Workspace, constants_of
from .grid_normals import enqueue_grid_normals
from .programs import kernels
from .vertex_normals import enqueue_vertex_normals


class _Slot:
    """Staging positions and their device buffer, used by every other frame."""

    def __init__(self, queue: cl.CommandQueue, frame_shape: tuple[int, ...], zero_copy: bool):
        self.staging = np.empty(frame_shape, np.float32)
        flags = cl.mem_flags.READ_ONLY
        if zero_copy:
            self.positions = cl.Buffer(queue.context, flags | cl.mem_flags.USE_HOST_PTR, hostbuf=self.staging)
        else:
            self.positions = cl.Buffer(queue.context, flags, self.staging.nbytes)
        # a device frame's count of unsafe rows (kernels/frame_check.cl), read back with its result
        self.unsafe_rows = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 4)
        self.busy: list[cl.Event] = []  # the last frame's commands that read this slot
        # that frame's host memory and buffers (the caller's positions with
        # copy=False, the result array the kernels write in place): kept alive
        # here until those commands finish, even if the caller drops its
        # PendingNormals, so the device never touches freed memory
        self.hold: tuple = ()


class Frames:
    """The OpenCL side of one NormalsPipeline (see clnormals.pipeline).

    Parameters
    ----------
    topology : Topology or Grid
    frame_shape, shape : a frame's and a result's shape
    options : weighting, crease_angle (None: vertex normals), rule, method
        ("auto", "clusters", "ring", "fused" or "gather": how vertex normals
        are computed; "auto" resolved here, into ``method``); validated
    queue : in-order pyopencl.CommandQueue, or None for the default one
    """

    def __init__(self, topology: Topology | Grid, frame_shape, shape, *, weighting, crease_angle, rule, method, queue):
        self.queue = queue if queue is not None else default_queue()
        if self.queue.properties & cl.command_queue_properties.OUT_OF_ORDER_EXEC_MODE_ENABLE:
            raise ValueError("queue must be in-order: the pipeline orders its frames by the queue")
        self.topology, self.frame_shape, self.shape = topology, frame_shape, shape
        self.weighting, self.crease_angle, self.rule = weighting, crease_angle, rule
        self.spacing = topology.spacing if isinstance(topology, Grid) else None
        # the topology's constants are shared with every other caller; the
        # workspace (scratch) is this pipeline's own
        self.workspace = None if isinstance(topology, Grid) else Workspace(constants_of(topology, self.queue.context))
        self.method = self.workspace.constants.steady_method(weighting) if method == "auto" else method
        self.zero_copy = buffers.shares_host_memory(self.queue.device)
        staging_shape = frame_shape if topology.n_vertices else (1, 3)
        self.slots = [_Slot(self.queue, staging_shape, self.zero_copy) for _ in range(2)]
        self.next = 0

    def submit(self, vertices, target, copy: bool):
        """Enqueue one frame (see NormalsPipeline.submit); returns
        ``(event, value, finish)`` for its PendingNormals."""
        device_input = isinstance(vertices, cl_array.Array)
        if device_input:
            frame = self._check_device_frame(vertices)
        else:
            frame = validate.host_frame(vertices, self.frame_shape, copy)
        slot = self.slots[self.next]
        if slot.busy:
            cl.wait_for_events(slot.busy)  # the frame two back has finished with this slot
        queue = self.queue
        positions, reads, keep, spacing, unsafe = slot.positions, None, None, self.spacing, None
        if device_input:
            reads = [cl.enqueue_copy(queue, slot.positions, frame.data, wait_for=frame.events)]
            unsafe = np.zeros(1, np.int32)
            reads = [self._count_unsafe_rows(slot, unsafe, reads)]
        else:
            # finite, then centred and scaled if float32 products need it (validate.frame_values)
            into = slot.staging if copy and slot.staging.shape == frame.shape else None
            safe, spacing = validate.frame_values(frame, into, self.spacing)
            if copy or safe is not frame:  # a frame that needed changing is copied, even with copy=False
                if safe is not slot.staging:
                    np.copyto(slot.staging, safe)
                frame = slot.staging
                if not self.zero_copy:  # else the slot's buffer already wraps its staging array
                    positions, reads = buffers.upload(queue, slot.staging, slot.positions)
            else:
                keep = frame  # held by the slot until this frame's commands finish
                # on a shared-memory device a buffer over the caller's array (~30 us, no pass over the data)
                positions, reads = buffers.upload(queue, frame, slot.positions)
        if self._needs_clusters():
            self._build_clusters(vertices if device_input else frame)
        normals, value, finish = self._result(target)
        event, finish = finish(self._enqueue(positions, normals, reads, spacing))
        slot.busy, slot.hold = [event], (keep, positions, normals, value, unsafe)
        self.next = 1 - self.next
        return event, value, finish, unsafe

    def wait(self) -> None:
        """Wait for every frame in flight."""
        for slot in self.slots:
            if slot.busy:
                cl.wait_for_events(slot.busy)

    def close(self) -> None:
        self.wait()
        self.queue.finish()
        self.slots = []
        self.workspace = None

    def _enqueue(self, positions: cl.Buffer, normals: cl.Buffer, wait_for, spacing=None) -> list[cl.Event]:
        queue, options = self.queue, {"weighting": self.weighting, "wait_for": wait_for}
        if isinstance(self.topology, Grid):
            grid = self.topology if spacing is None else self.topology.with_spacing(spacing)
            return enqueue_grid_normals(queue, grid, positions, normals, **options)
        if self.crease_angle is None:
            return enqueue_vertex_normals(queue, self.workspace, positions, normals, method=self.method, **options)
        return enqueue_corner_normals(
            queue, self.workspace, positions, normals, crease_angle=self.crease_angle, rule=self.rule, **options
        )

    def _needs_clusters(self) -> bool:
        """Vertex normals of a Topology with method "clusters", and corner
        normals of one without internal reordering, run on its cluster
        layout, built at the first frame whose positions give a locality
        order (clusters.build: not the pipeline's warm-up frame of
        zeros, whose layout ran every later frame ~1.5x as long)."""
        if self.workspace is None or (self.crease_angle is not None and self.topology.is_reordered):
            return False
        if self.crease_angle is None and self.method != "clusters":
            return False
        return self.workspace.constants.clusters() is None

    def _build_clusters(self, frame) -> None:
        if isinstance(frame, cl_array.Array):
            frame = frame.get(self.queue)  # once per Topology and context: the layout is kept
        vertices = np.ascontiguousarray(frame, np.float32).reshape(-1, 3)
        self.workspace.constants.build_clusters(self.queue, vertices, self.weighting)

    def _count_unsafe_rows(self, slot: _Slot, count: np.ndarray, wait_for) -> cl.Event:
        """Count the slot's unsafe rows into ``count`` (1,) int32, without
        waiting: it is read back before the frame's last event completes (an
        in-order queue).  Returns the event the frame's kernels wait for."""
        queue = self.queue
        zeroed = cl.enqueue_fill_buffer(queue, slot.unsafe_rows, np.int32(0), 0, 4, wait_for=wait_for)
        kernel = kernels(queue.context, "frame_check.cl")["count_unsafe_rows"]
        columns = 1 if self.spacing is not None else 3
        n_rows = self.topology.n_vertices
        arguments = (slot.positions, slot.unsafe_rows, np.int32(columns), np.int32(n_rows))
        counted = buffers.launch(kernel, queue, n_rows, *arguments, wait_for=[zeroed])
        cl.enqueue_copy(queue, count, slot.unsafe_rows, is_blocking=False, wait_for=[counted])
        return counted

    def _check_device_frame(self, vertices: cl_array.Array) -> cl_array.Array:
        if vertices.dtype != np.float32:
            raise TypeError(f"a device frame must have dtype float32; found {vertices.dtype}")
        if vertices.shape != self.frame_shape:
            raise ValueError(f"vertices must have shape {self.frame_shape}; found {vertices.shape}")
        if not vertices.flags.c_contiguous or vertices.offset != 0:
            raise ValueError("a device frame must be C-contiguous, with offset 0")
        if vertices.context != self.queue.context:
            raise ValueError("a device frame must live in the pipeline's context")
        return vertices

    def _result(self, target):
        """(device buffer the kernels write, the value result() returns,
        finish(events) -> (event, publish or None))."""
        if isinstance(target, str) and target == "device":
            array = cl_array.empty(self.queue, self.shape, np.float32)
            return array.data, array, lambda events: (events[-1], None)
        host = np.empty(self.shape, np.float32) if isinstance(target, str) else target
        output = buffers.HostOutput(self.queue, host)
        return output.buffer, host, output.finish
