"""Device state of a Topology, owned by the OpenCL backend.

* ``TopologyConstants``: the Topology's arrays on one context, uploaded once
  each on first use and shared by every caller, and its cluster layout
  (clusters.py), built once.  Kept in a cache of this
  module keyed weakly on the Topology (a Topology knows nothing of devices;
  its entries go when it does).
* ``Workspace``: one caller's scratch buffers on those constants, with the
  lock that serialises that caller's use of them.  One-shot calls share one
  workspace per (topology, context); each NormalsPipeline has its own, so
  frames in flight never wait on (or clobber) another caller's call.
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pyopencl as cl

from ...topology import Topology
from . import buffers, clusters, ring, row_order, topology_build
from .programs import kernels


class TopologyConstants:
    """The read-only device buffers of one Topology on one context (use ``constants_of``)."""

    def __init__(self, topology: Topology, context: cl.Context):
        # weakly: the cache holding these constants is keyed weakly on the
        # Topology, and a strong reference here kept every Topology (and its
        # device buffers) alive for good, one-shot calls' ones included
        self._topology = weakref.ref(topology)
        self.context = context
        self._buffers: dict[str, cl.Buffer] = {}
        self._lock = threading.Lock()
        self._derived: dict[str, cl.Buffer] = {}
        self._derived_lock = threading.Lock()  # not _lock: a make() reads the topology arrays
        self._clusters: clusters.ClusterLayout | None = None
        self._ring: ring.RingLayout | None = None
        self._ring_lock = threading.Lock()  # not _lock: ring.build reads the constants
        self._prefers_ring: dict[str, bool] = {}  # ring.prefers_ring by weighting, decided once
        self._automatic_calls = 0

    @property
    def topology(self) -> Topology:
        """The Topology (alive while anyone computes on it: its callers hold it)."""
        topology = self._topology()
        if topology is None:
            raise ReferenceError("the Topology of these device constants is gone")
        return topology

    def clusters(self) -> clusters.ClusterLayout | None:
        """The cluster layout, if built."""
        return self._clusters

    def build_clusters(
        self, queue: cl.CommandQueue, vertices: np.ndarray, weighting: str
    ) -> clusters.ClusterLayout | None:
        """The cluster layout, built on first request with ``vertices``
        ((V, 3) float32, caller order) giving the locality order; None (not
        built, a later request may build it) where they give none
        (clusters.build: all points equal).  The caller then runs without
        the layout: the rows kernels give the same bits."""
        if self._clusters is not None:  # every call asks: no locks once built
            return self._clusters
        with self._lock:
            if self._clusters is None:
                group = clusters.group_size(self.context, weighting)
                self._clusters = clusters.build(queue, self.topology, vertices, group)
            return self._clusters

    def ring(self, queue: cl.CommandQueue) -> ring.RingLayout:
        """The one-ring layout (ring.build), built on first request."""
        if self._ring is not None:  # every call asks: no locks once built
            return self._ring
        with self._ring_lock:
            if self._ring is None:
                self._ring = ring.build(queue, self)
            return self._ring

    def prefers_ring(self, weighting: str) -> bool:
        """For ``method="auto"``: ring.prefers_ring of the Topology with
        ``weighting`` on this context's device, decided once (a function of
        those alone)."""
        found = self._prefers_ring.get(weighting)
        if found is None:
            found = self._prefers_ring[weighting] = ring.prefers_ring(self.topology, weighting, self.context.devices[0])
        return found

    def steady_method(self, weighting: str) -> str:
        """What ``method="auto"`` runs with ``weighting`` once the layouts are
        built: "ring" where prefers_ring, else "clusters" (whose first call
        vertex_normals runs as "rows", prefers_clusters)."""
        return "ring" if self.prefers_ring(weighting) else "clusters"

    def prefers_clusters(self) -> bool:
        """For ``method="auto"``: whether this call should use the cluster
        layout.  It is built on the second such call: by then the Topology
        is being reused, and the first call (often the only one) did not pay
        for a layout it would not use again."""
        with self._lock:
            self._automatic_calls += 1
            return self._clusters is not None or self._automatic_calls >= 2

    def __getitem__(self, name: str) -> cl.Buffer:
        """The topology array ``name`` (e.g. "order", "slots"), uploaded on
        first use; the layouts built on the device where it can
        (topology_build), else by the Topology itself."""
        with self._lock:
            buffer = self._buffers.get(name)
            if buffer is None:
                self._build_on_device(name)
                buffer = buffers.constant(self.context, getattr(self.topology, name))
                self._buffers[name] = buffer
            return buffer

    def derived(self, name: str, make) -> cl.Buffer:
        """A read-only buffer computed from the topology arrays alone, by
        ``make()`` (which waits for its kernels: a caller on another queue
        may read it next) on the first request; later requests take no lock."""
        return buffers.made_once(self._derived, self._derived_lock, name, make)

    def _build_on_device(self, name: str) -> None:
        build = _DEVICE_BUILDS.get(name)
        if build is None:
            return
        device = self.context.devices[0]
        if topology_build.can_build(device, self.topology):
            build(cl.CommandQueue(self.context, device), self.topology)


_CSR = ("csr_offsets", "csr_corners", "corner_slots", "overflow_vertices")
_DEVICE_BUILDS = {
    **dict.fromkeys(_CSR, topology_build.build_vertex_layout),
    **dict.fromkeys(("slots", "overflow_offsets", "overflow"), topology_build.build_fused_layout),
    **dict.fromkeys(("corner_links", "slot_links"), topology_build.build_corner_links),
}


class _Entry:
    """A Topology's constants and shared one-shot workspace on each context."""

    def __init__(self):
        self.constants: dict[cl.Context, TopologyConstants] = {}
        self.workspaces: dict[cl.Context, Workspace] = {}


_cache: weakref.WeakKeyDictionary[Topology, _Entry] = weakref.WeakKeyDictionary()
_cache_lock = threading.Lock()


def _entry(topology: Topology) -> _Entry:
    with _cache_lock:
        entry = _cache.get(topology)
        if entry is None:
            entry = _cache[topology] = _Entry()
        return entry


def constants_of(topology: Topology, context: cl.Context) -> TopologyConstants:
    """The TopologyConstants of ``topology`` on ``context``, made once."""
    entry = _entry(topology)
    with _cache_lock:
        found = entry.constants.get(context)
        if found is None:
            found = entry.constants[context] = TopologyConstants(topology, context)
        return found


def shared_workspace(topology: Topology, context: cl.Context) -> Workspace:
    """The workspace that one-shot calls on ``topology`` and ``context``
    share.  Its scratch comes from, and goes back to, ``buffers.spares``
    (every call on it completes before it returns, so when the Topology
    goes no kernel is using them)."""
    constants = constants_of(topology, context)
    entry = _entry(topology)
    with _cache_lock:
        found = entry.workspaces.get(context)
        if found is None:
            found = entry.workspaces[context] = Workspace(constants, spares=True)
        return found


def compute_once(queue: cl.CommandQueue, topology: Topology, vertices: np.ndarray, result: np.ndarray, enqueue):
    """A one-shot call, as a pipeline of depth one: upload ``vertices``, run
    ``enqueue(workspace, positions, output_buffer, wait_for) -> events`` in
    the topology's shared workspace, and wait for ``result`` (the host
    array the kernels write, returned)."""
    workspace = shared_workspace(topology, queue.context)
    with workspace.lock:
        positions, uploaded = buffers.upload(queue, vertices)
        output = buffers.HostOutput(queue, result)
        return output.fetch(enqueue(workspace, positions, output.buffer, uploaded))


class Workspace:
    """Scratch buffers for computing on one Topology's constants.

    Hold ``lock`` from enqueueing the kernels until they complete: scratch
    buffers are reused by the next call."""

    def __init__(self, constants: TopologyConstants, *, spares: bool = False):
        """``spares``: take scratch from ``buffers.spares`` and give it back
        when this workspace goes (only for a workspace whose calls complete
        before they return: not a pipeline's, whose frames may be in flight)."""
        self.constants = constants
        self.context = constants.context
        self.reordered = self.topology.is_reordered
        self.lock = threading.Lock()
        self._scratch: dict[str, cl.Buffer] = {}
        self._spares = spares
        if spares:
            weakref.finalize(self, buffers.spares.give, self.context, self._scratch)

    @property
    def topology(self) -> Topology:
        return self.constants.topology

    def scratch(self, name: str, nbytes: int) -> cl.Buffer:
        """A read-write buffer of at least ``nbytes``, kept for reuse."""
        buffer = self._scratch.get(name)
        if buffer is None or buffer.size < nbytes:
            if self._spares:
                buffer = buffers.spares.take(self.context, name, nbytes)
            else:
                buffer = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, max(nbytes, 16))
            self._scratch[name] = buffer
        return buffer

    def cluster_magnitudes(self, queue: cl.CommandQueue | None = None) -> cl.Buffer:
        """The buffer for the cluster kernels' per-cluster largest magnitudes
        ((n_clusters,) uint32; the layout must be built), poisoned on
        ``queue`` when given (for a kernel about to write it)."""
        nbytes = 4 * max(1, self.constants.clusters().n_clusters)
        magnitudes = self.scratch("cluster_magnitudes", nbytes)
        if queue is not None:
            buffers.poison(queue, magnitudes, nbytes)
        return magnitudes

    def to_internal(self, queue: cl.CommandQueue, positions: cl.Buffer, wait_for=None):
        """Positions in the internal order: ``(buffer, packed, wait_for)``.

        Without reordering that is ``positions`` itself (packed (V * 3)
        floats); otherwise a float4 scratch copy made by gather_positions."""
        if not self.reordered:
            return positions, True, wait_for
        n = self.topology.n_vertices
        internal = self.scratch("internal_positions", 16 * n)
        buffers.poison(queue, internal, 16 * n)
        kernel = kernels(self.context, "gather_positions.cl")["gather_positions"]
        event = buffers.launch(
            kernel, queue, n, positions, self.constants["order"], internal, np.int32(n), wait_for=wait_for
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
        return [row_order.enqueue_restore(queue, internal, self.constants["rank"], output, n, wait_for)]
