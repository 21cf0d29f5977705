"""Backends: two ways of computing every operation, behind one contract.

* ``numpy`` (clnormals.backends.numpy): the float64 specification.
* ``opencl`` (clnormals.backends.opencl): the kernels in kernels/, on one
  pyopencl queue.

``get(name, queue)`` returns an object with the operations below as
callables of exactly these arguments (the numpy module itself, or an
``OpenCL`` bound to a queue).  Arguments arrive validated (clnormals.validate)
and ``out`` is always given by the public layer (clnormals.api), so both
return the same shapes and dtypes; every preparation a backend needs
(quantizing, cofactors, generated source) happens inside it.

    face_normals(vertices, topology, *, out=None, areas_out=None) -> (normals, areas)
    vertex_normals(vertices, topology, weighting="area", *, method="auto", out=None)
    corner_normals(vertices, topology, crease_angle, weighting="area", rule="cone", *, out=None)
    grid_normals(frame, grid, weighting="area", *, out=None)
    sphere_normals(vertices, center, signs=None, *, out=None)
    concavity_signs(vertices, topology, center, *, out=None)
    transform_normals(normals, matrices, *, out=None)
    implicit_normals(vertices, surface, step, *, out=None)

A backend may also offer ``vertex_normals_unchecked(vertices, topology,
weighting, *, method, out)`` and ``corner_normals_unchecked(vertices,
topology, crease_angle, weighting, rule, *, out)``: the same normals from
(V, 3) float32 C-contiguous positions whose range the public layer has not
checked (the backend checks it where it reads them), or None, ``out``
perhaps written, where it cannot; the public layer then validates the
positions as usual.

Only the opencl subpackage imports pyopencl; it is imported on first use.
"""

from __future__ import annotations

from .. import validate
from ..validate import BACKENDS

OPERATIONS = (
    "face_normals",
    "vertex_normals",
    "corner_normals",
    "grid_normals",
    "sphere_normals",
    "concavity_signs",
    "transform_normals",
    "implicit_normals",
)
"""The operations every backend implements, with the same arguments."""


def get(name: str, queue=None):
    """The backend ``name`` (one of BACKENDS); ``queue`` (a pyopencl
    CommandQueue, or None for the default device) is used by "opencl" only."""
    if validate.backend(name) == "numpy":
        from . import numpy

        return numpy
    from .opencl import OpenCL

    return OpenCL(queue)


__all__ = ["BACKENDS", "OPERATIONS", "get"]
