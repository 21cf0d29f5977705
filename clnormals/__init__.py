"""clnormals: normals of triangle meshes, computed by OpenCL kernels.

Public API (see README.md, docs/guide.md and docs/architecture.md); every
function that computes takes ``backend="opencl"`` (default) or ``"numpy"``
(the float64 specification) and ``out=``:

- ``vertex_normals(vertices, faces_or_topology, *, weighting="area", backend="opencl")``
- ``face_normals(vertices, faces, *, backend="opencl", return_areas=False)``
- ``corner_normals(vertices, faces_or_topology, *, crease_angle=30, weighting="area", rule="cone")``
- ``soup_normals(triangles, *, crease_angle=None, ...)``: STL-style triangle lists
- ``weld(points, tolerance=0.0)``: which points of a soup are one vertex
- ``split_vertices(vertices, faces, corner_normals)``: an export-ready mesh
- ``Topology(faces, n_vertices)``: connectivity built once, reused every frame
- ``reorder_mesh(vertices, faces, method="rcm")``: renumber a mesh once for memory locality
- ``NormalsPipeline(topology, ...)``: deforming meshes, double-buffered
  (``submit``/``compute``/``map``); ``vertex_normals_batch``, ``corner_normals_batch``
- ``grid_normals(points (H, W, 3))``, ``heightfield_normals(heights (H, W), spacing)``:
  regular grids without an adjacency list; ``grid_to_mesh``; ``Grid`` for pipelines
- ``diagnose(vertices, faces)``: degenerate faces, isolated vertices, boundary,
  non-manifold and inconsistently wound edges
- ``sphere_normals``, ``fit_sphere``, ``concavity_signs``, ``implicit_normals``,
  ``approximation_error``, ``transform_normals``: normals without adjacency
"""

from .api import (
    corner_normals,
    face_normals,
    grid_normals,
    heightfield_normals,
    soup_normals,
    vertex_normals,
)
from .approximate import (
    approximation_error,
    concavity_signs,
    fit_sphere,
    implicit_normals,
    sphere_normals,
    transform_normals,
)
from .diagnose import Diagnosis, diagnose
from .grid import Grid, grid_to_mesh
from .implicit import BUILTINS as IMPLICIT_BUILTINS
from .implicit import ImplicitExpressionError
from .pipeline import NormalsPipeline, PendingNormals, corner_normals_batch, vertex_normals_batch
from .split import split_vertices
from .topology import REORDER_METHODS, Topology, reorder_mesh
from .validate import BACKENDS, DIAGONALS, RULES, WEIGHTINGS
from .weld import weld

__version__ = "0.1.0"

__all__ = [
    "BACKENDS",
    "DIAGONALS",
    "IMPLICIT_BUILTINS",
    "REORDER_METHODS",
    "RULES",
    "WEIGHTINGS",
    "Diagnosis",
    "Grid",
    "ImplicitExpressionError",
    "NormalsPipeline",
    "PendingNormals",
    "Topology",
    "__version__",
    "approximation_error",
    "concavity_signs",
    "corner_normals",
    "corner_normals_batch",
    "diagnose",
    "face_normals",
    "fit_sphere",
    "grid_normals",
    "grid_to_mesh",
    "heightfield_normals",
    "implicit_normals",
    "reorder_mesh",
    "soup_normals",
    "sphere_normals",
    "split_vertices",
    "transform_normals",
    "vertex_normals",
    "vertex_normals_batch",
    "weld",
]
