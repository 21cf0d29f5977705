"""The OpenCL backend: the kernels in kernels/, behind the same operations
and arguments as clnormals.backends.numpy (see clnormals.backends).

``OpenCL(queue)`` binds the operations to one in-order queue (the default
device's when None: clnormals.backends.opencl.context).  Its modules: one per
operation family (vertex_normals, corner_normals, face_normals,
grid_normals, approximate), each with an ``enqueue_*`` function on device
buffers and a one-shot function on host arrays; buffers (uploads, results,
the one launch helper), programs (the build cache), device_topology (the
Topology's device state and per-caller workspaces) and pipeline (the frames
of NormalsPipeline).
"""

from __future__ import annotations

import numpy as np

from ...topology import Topology
from . import corner_normals, face_normals, grid_normals, vertex_normals, vertex_stream
from .context import NoDeviceError, all_devices, choose_device, default_queue, default_reason
from .programs import KernelBuildError, kernel_dir


class OpenCL:
    """The operations of clnormals.backends on one pyopencl queue."""

    def __init__(self, queue=None):
        self.queue = queue if queue is not None else default_queue()

    def face_normals(self, vertices, topology, *, out=None, areas_out=None) -> tuple[np.ndarray, np.ndarray]:
        return face_normals.face_normals(vertices, topology, queue=self.queue, out=out, areas_out=areas_out)

    def vertex_normals(self, vertices, topology, weighting="area", *, method="auto", out=None) -> np.ndarray:
        """``topology``: a Topology, or raw (F, 3) int32/int64 faces (range
        checked here).  "auto": for a Topology "ring" where ring.prefers_ring,
        else "rows" on its first call and "clusters" after
        (vertex_normals.vertex_normals); for raw faces "stream" where the
        device runs it (a CPU), else "gather"."""
        raw = not isinstance(topology, Topology)
        if method == "auto" and raw:
            method = "stream" if vertex_stream.stream_count(self.queue.device, vertices.shape[0]) else "gather"
        if method == "stream":
            faces = topology if raw else topology.faces
            return vertex_stream.vertex_normals_stream(vertices, faces, weighting, queue=self.queue, out=out)
        if raw:
            topology = Topology(topology, vertices.shape[0])
        return vertex_normals.vertex_normals(vertices, topology, weighting, method=method, queue=self.queue, out=out)

    def vertex_normals_unchecked(
        self, vertices, topology, weighting="area", *, method="auto", out
    ) -> np.ndarray | None:
        """vertex_normals of (V, 3) float32 C-contiguous positions not yet
        range-checked, checked by the cluster kernel as it reads them; None
        where it cannot run or the check fails (vertex_normals.vertex_normals_unchecked)."""
        return vertex_normals.vertex_normals_unchecked(
            vertices, topology, weighting, method=method, queue=self.queue, out=out
        )

    def corner_normals(
        self, vertices, topology, crease_angle, weighting="area", rule="cone", *, out=None
    ) -> np.ndarray:
        return corner_normals.corner_normals(
            vertices, topology, crease_angle, weighting, rule, queue=self.queue, out=out
        )

    def corner_normals_unchecked(
        self, vertices, topology, crease_angle, weighting="area", rule="cone", *, out
    ) -> np.ndarray | None:
        """corner_normals as vertex_normals_unchecked (corner_normals.corner_normals_unchecked)."""
        return corner_normals.corner_normals_unchecked(
            vertices, topology, crease_angle, weighting, rule, queue=self.queue, out=out
        )

    def grid_normals(self, frame, grid, weighting="area", *, out=None) -> np.ndarray:
        return grid_normals.grid_normals(frame, grid, weighting, queue=self.queue, out=out)

    def sphere_normals(self, vertices, center, signs=None, *, out=None) -> np.ndarray:
        from . import approximate  # imported on first use: it pulls in the implicit and concavity modules

        return approximate.sphere_normals(vertices, center, signs, queue=self.queue, out=out)

    def concavity_signs(self, vertices, topology, center, *, out=None) -> np.ndarray:
        from . import approximate  # imported on first use: it pulls in the implicit and concavity modules

        return approximate.concavity_signs(vertices, topology, center, queue=self.queue, out=out)

    def transform_normals(self, normals, matrices, *, out=None) -> np.ndarray:
        from . import approximate  # imported on first use: it pulls in the implicit and concavity modules

        return approximate.transform_normals(normals, matrices, queue=self.queue, out=out)

    def implicit_normals(self, vertices, surface, step, *, out=None) -> np.ndarray:
        from . import approximate  # imported on first use: it pulls in the implicit and concavity modules

        return approximate.implicit_normals(vertices, surface, step, queue=self.queue, out=out)


__all__ = [
    "KernelBuildError",
    "NoDeviceError",
    "OpenCL",
    "all_devices",
    "choose_device",
    "default_queue",
    "default_reason",
    "kernel_dir",
]
