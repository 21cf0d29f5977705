"""The range check of float32 positions on the device, for the calls that
run on a Topology's cluster layout (docs/architecture.md, "How a call
flows"; docs/performance.md, "the range check on the device").

The cluster kernels write each cluster's largest |coordinate| as they read
the positions (``Workspace.cluster_magnitudes``); ``compute_checked`` reads
those back with the result, and adds the listed vertices' rows, which no
cluster owns.  ``validate.enters_unchanged`` then decides exactly as
``validate.positions`` would.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ... import validate
from ...topology import Topology
from . import clusters
from .device_topology import compute_once, constants_of

DEVICE_CHECK_VERTICES = 32768
"""The fewest vertices whose range is checked on the device: below it the
host's pass costs less than reading the clusters' magnitudes back (one more
command).  Measured on PoCL here, vertex normals back to back: 642 vertices
0.158-0.166 ms a call checked on the device against 0.140-0.163 on the host;
the bunny (35k) 0.60-0.63 against 0.62-0.73."""


def checkable_layout(topology: Topology, context: cl.Context) -> clusters.ClusterLayout | None:
    """``topology``'s cluster layout on ``context`` where positions can be
    checked on it: built already (never from unchecked positions), with
    V >= DEVICE_CHECK_VERTICES; else None."""
    if topology.n_vertices < DEVICE_CHECK_VERTICES:
        return None
    return constants_of(topology, context).clusters()


def compute_checked(
    queue: cl.CommandQueue, topology: Topology, layout, vertices: np.ndarray, result: np.ndarray, enqueue
) -> bool:
    """``compute_once(queue, topology, vertices, result, enqueue)``, where
    ``enqueue`` runs a cluster kernel on ``layout`` that writes the
    workspace's cluster_magnitudes; then whether ``vertices`` ((V, 3)
    float32, caller order) enter the kernels unchanged, so that ``result``
    holds what the host-checked call gives.  Where not, ``result`` is
    written all the same."""
    magnitudes = np.empty(layout.n_clusters, np.uint32)

    def enqueue_and_read(workspace, positions, output, wait_for):
        done = enqueue(workspace, positions, output, wait_for)
        if not layout.n_clusters:
            return done
        read = cl.enqueue_copy(queue, magnitudes, workspace.cluster_magnitudes(), wait_for=done, is_blocking=False)
        return [*done, read]

    compute_once(queue, topology, vertices, result, enqueue_and_read)
    return validate.enters_unchanged(clusters.largest_magnitude(layout, magnitudes, vertices))
