"""Public functions: validate once, then dispatch to a backend.

``backend="opencl"`` (default) runs the kernels in kernels/ on an OpenCL
device; ``backend="numpy"`` runs the float64 reference (clnormals.reference)
on the same float32-rounded positions and returns float32.  There is no
silent fallback: without an OpenCL device the OpenCL backend raises
``NoDeviceError``, which explains how to get one.
"""

from __future__ import annotations

import numpy as np

from . import reference, validate
from .topology import Topology

BACKENDS = ("opencl", "numpy")


def _backend(value: str) -> str:
    if value not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}; found {value!r}")
    return value


def _queue(queue):
    if queue is not None:
        return queue
    from .opencl import default_queue

    return default_queue()


def _topology(vertices: np.ndarray, faces_or_topology) -> Topology:
    """A Topology for ``vertices``: the one given, or one built (without
    reordering: a one-off call would not repay it) from the faces given."""
    if isinstance(faces_or_topology, Topology):
        if faces_or_topology.n_vertices != vertices.shape[0]:
            raise ValueError(
                f"vertices has {vertices.shape[0]} rows but the topology was built for "
                f"{faces_or_topology.n_vertices} vertices"
            )
        return faces_or_topology
    return Topology(faces_or_topology, vertices.shape[0], reorder=None)


def face_normals(vertices, faces=None, *, backend: str = "opencl", queue=None, return_areas: bool = False):
    """Unit normal (and optionally area) of every face.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces : (F, 3) int array_like, counter-clockwise; or a Topology
    backend : "opencl" or "numpy"
    queue : pyopencl.CommandQueue, optional (default device otherwise)
    return_areas : also return the areas

    Returns
    -------
    normals : (F, 3) float32, ``c / |c|`` with ``c = (p1 - p0) x (p2 - p0)``;
        (0, 0, 0) for a zero-area face
    areas : (F,) float32, ``|c| / 2`` (only with ``return_areas=True``)
    """
    raw_vertices, raw_faces = validate.split_mesh(vertices, faces)
    vertices = validate.vertices(raw_vertices)
    if isinstance(raw_faces, Topology):
        faces = _topology(vertices, raw_faces).faces
    else:
        faces = validate.faces(raw_faces, vertices.shape[0])
    if _backend(backend) == "numpy":
        normals, areas = reference.face_normals(vertices, faces)
        normals, areas = normals.astype(np.float32), areas.astype(np.float32)
    else:
        from . import opencl

        normals, areas = opencl.face_normals(vertices, faces, queue=_queue(queue))
    return (normals, areas) if return_areas else normals


def vertex_normals(
    vertices,
    faces_or_topology=None,
    *,
    weighting: str = "area",
    backend: str = "opencl",
    queue=None,
    method: str = "auto",
) -> np.ndarray:
    """Smooth per-vertex normals ``N_v = normalize(sum_{corners at v} w n_f)``.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces_or_topology : (F, 3) int array_like, or a Topology built once and
        reused (faster: its adjacency stays on the device)
    weighting : "area" (default; equals summing unnormalized face normals),
        "angle" (Thürmer-Wüthrich; trimesh's and Blender's default),
        "uniform" (Gouraud), or "max" (Max 1999, exact on spheres)
    backend : "opencl" (default) or "numpy" (float64 reference)
    queue : pyopencl.CommandQueue, optional (default device otherwise)
    method : OpenCL only: "fused" (one kernel over per-vertex face pairs),
        "gather" (face kernel, then a CSR gather), or "auto" (default):
        "fused" for a Topology, which is built to be reused, and "gather" for
        raw faces, whose one-off call would not repay the fused layout's
        build.  All compute the same definition (results differ in the last
        bits only); the same call always gives the same bits.

    Returns
    -------
    (V, 3) float32, C-contiguous, in the caller's vertex order: unit rows, or
    (0, 0, 0) for a vertex with no face of non-zero area.
    """
    raw_vertices, raw_faces = validate.split_mesh(vertices, faces_or_topology)
    vertices = validate.vertices(raw_vertices)
    weighting = validate.weighting(weighting)
    topology = _topology(vertices, raw_faces)
    if _backend(backend) == "numpy":
        return reference.vertex_normals(vertices, topology.faces, weighting).astype(np.float32)
    from . import opencl

    if method == "auto":
        method = "fused" if isinstance(raw_faces, Topology) else "gather"
    if method not in opencl.METHODS:
        raise ValueError(f"method must be one of {(*opencl.METHODS, 'auto')}; found {method!r}")
    return opencl.vertex_normals(vertices, topology, weighting, queue=_queue(queue), method=method)
