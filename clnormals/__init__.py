"""clnormals: normals of triangle meshes, computed by OpenCL kernels.

Public API (see README.md and DESIGN):

- ``vertex_normals(vertices, faces_or_topology, *, weighting="area", backend="opencl")``
- ``face_normals(vertices, faces, *, backend="opencl", return_areas=False)``
- ``Topology(faces, n_vertices)``: connectivity built once, reused every frame
"""

from .api import BACKENDS, face_normals, vertex_normals
from .topology import Topology
from .validate import WEIGHTINGS

__version__ = "0.1.0"

__all__ = ["BACKENDS", "WEIGHTINGS", "Topology", "__version__", "face_normals", "vertex_normals"]
