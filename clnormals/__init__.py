"""clnormals: normals of triangle meshes, computed by OpenCL kernels.

Public API (see README.md and DESIGN):

- ``vertex_normals(vertices, faces_or_topology, *, weighting="area", backend="opencl")``
- ``face_normals(vertices, faces, *, backend="opencl", return_areas=False)``
- ``Topology(faces, n_vertices)``: connectivity built once, reused every frame
- ``reorder_mesh(vertices, faces)``: renumber a mesh once for memory locality
"""

from .api import BACKENDS, face_normals, vertex_normals
from .topology import Topology, reorder_mesh
from .validate import WEIGHTINGS

__version__ = "0.1.0"

__all__ = ["BACKENDS", "WEIGHTINGS", "Topology", "__version__", "face_normals", "reorder_mesh", "vertex_normals"]
