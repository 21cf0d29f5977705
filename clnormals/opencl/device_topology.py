"""A Topology's arrays on one OpenCL context: uploaded once, reused by every
call and every frame, plus scratch buffers sized for the mesh."""

from __future__ import annotations

import threading

import numpy as np
import pyopencl as cl

from ..topology import Topology
from . import buffers
from .programs import kernels


class DeviceTopology:
    """Device buffers of one Topology on one context (use ``of``)."""

    def __init__(self, topology: Topology, context: cl.Context):
        self.topology = topology
        self.context = context
        self.reordered = topology.is_reordered
        self.lock = threading.Lock()  # guards the scratch buffers shared by calls
        self._constants: dict[str, cl.Buffer] = {}
        self._scratch: dict[str, cl.Buffer] = {}

    @classmethod
    def of(cls, topology: Topology, context: cl.Context) -> DeviceTopology:
        """The DeviceTopology of ``topology`` on ``context``, made once."""
        found = topology._device.get(context)
        if found is None:
            found = topology._device.setdefault(context, cls(topology, context))
        return found

    def constant(self, name: str) -> cl.Buffer:
        """Upload the topology array ``name`` (e.g. "order", "slots") on first use."""
        buffer = self._constants.get(name)
        if buffer is None:
            buffer = buffers.constant(self.context, getattr(self.topology, name))
            self._constants[name] = buffer
        return buffer

    def scratch(self, name: str, nbytes: int) -> cl.Buffer:
        """A read-write buffer of at least ``nbytes``, kept for reuse."""
        buffer = self._scratch.get(name)
        if buffer is None or buffer.size < nbytes:
            buffer = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, max(nbytes, 16))
            self._scratch[name] = buffer
        return buffer

    def to_internal(self, queue: cl.CommandQueue, positions: cl.Buffer, wait_for=None):
        """Positions in the internal order: ``(buffer, packed, wait_for)``.

        Without reordering that is ``positions`` itself (packed (V * 3)
        floats); otherwise a float4 scratch copy made by gather_positions."""
        if not self.reordered:
            return positions, True, wait_for
        n = self.topology.n_vertices
        internal = self.scratch("internal_positions", 16 * n)
        buffers.poison(queue, internal, 16 * n)
        kernel = kernels(self.context, "gather_positions.cl", ("gather_positions",))["gather_positions"]
        event = buffers.launch(
            kernel, queue, n, positions, self.constant("order"), internal, np.int32(n), wait_for=wait_for
        )
        return internal, False, [event]

    def internal_output(self, queue: cl.CommandQueue, output: cl.Buffer, row_bytes: int) -> cl.Buffer:
        """Where kernels write per-vertex rows: ``output`` itself, or a
        scratch buffer that ``from_internal`` copies back to it."""
        if not self.reordered:
            return output
        n = self.topology.n_vertices
        internal = self.scratch("internal_output", row_bytes * n)
        buffers.poison(queue, internal, row_bytes * n)
        return internal

    def from_internal(self, queue: cl.CommandQueue, internal: cl.Buffer, output: cl.Buffer, wait_for) -> list:
        """Copy (V * 3) float rows from the internal order to the caller's."""
        if not self.reordered:
            return wait_for
        n = self.topology.n_vertices
        kernel = kernels(self.context, "restore_order.cl", ("restore_order",))["restore_order"]
        return [
            buffers.launch(kernel, queue, n, internal, self.constant("rank"), output, np.int32(n), wait_for=wait_for)
        ]
