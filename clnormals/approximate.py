"""Normals without adjacency (docs/algorithms.md): sphere and
implicit-surface approximations, concavity signs, normal transforms, and how
good an approximation is.

As in clnormals.api: validate, look up the backend (the OpenCL kernels by
default, the float64 specification with ``backend="numpy"``), call.
"""

from __future__ import annotations

import numpy as np

from . import backends, implicit, metrics, validate
from .api import mesh_arguments, vertex_normals


def sphere_normals(
    vertices, center=None, signs=None, *, backend: str = "opencl", queue=None, out: np.ndarray | None = None
) -> np.ndarray:
    """The sphere approximation ``n = sign * normalize(p - center)``.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (its vertices)
    center : (3,) float, default the centroid of the vertices (``fit_sphere``
        gives a better one for a sphere-like mesh)
    signs : (V,) of +1 / -1 (``concavity_signs``), default all +1
    backend, queue : as for vertex_normals
    out : (V, 3) float32 C-contiguous array to write into, optional

    Returns
    -------
    (V, 3) float32 unit rows; (0, 0, 0) for a vertex at the center.
    """
    vertices = validate.vertices(validate.vertices_of(vertices))
    center = validate.center(center, vertices)
    signs = validate.signs(signs, len(vertices))
    out = validate.output_or_new(out, vertices.shape, reads=(vertices,))
    return backends.get(backend, queue).sphere_normals(vertices, center, signs, out=out)


def fit_sphere(vertices) -> tuple[np.ndarray, float]:
    """Least-squares sphere through the vertices (the algebraic fit:
    |p|^2 = 2 p . c + d, solved for c and d in float64, then
    r = sqrt(d + |c|^2)).

    Parameters
    ----------
    vertices : (V, 3) float array_like, at least 4 points not on one plane;
        or a trimesh.Trimesh (its vertices)

    Returns
    -------
    center : (3,) float64
    radius : float
    """
    points = validate.vertices(validate.vertices_of(vertices)).astype(np.float64)
    offset = points.mean(axis=0) if len(points) else np.zeros(3)
    local = points - offset  # centered for conditioning
    system = np.column_stack([2 * local, np.ones(len(local))])
    if len(points) < 4 or np.linalg.matrix_rank(system) < 4:
        raise ValueError("fit_sphere needs at least 4 vertices that do not all lie on one plane")
    solution, *_ = np.linalg.lstsq(system, (local**2).sum(axis=1), rcond=None)
    center = solution[:3]
    return center + offset, float(np.sqrt(max(solution[3] + center @ center, 0.0)))


def concavity_signs(
    vertices, faces=None, center=None, *, backend: str = "opencl", queue=None, out: np.ndarray | None = None
) -> np.ndarray:
    """Per vertex, +1 where moving from the vertex towards the center enters
    the solid (so the outward normal points away from the center), -1 where
    it leaves it: ``inside(center) XOR (odd number of mesh crossings on the
    open segment from the vertex to the center)``, with ``inside(center)``
    the parity of a ray from the center (the seed's heuristic).

    Decided exactly on a copy of the mesh snapped to an integer grid of
    2**19 steps across its bounding box (moving points by at most 2**-20 of
    its extent), with symbolic perturbation for segments through an edge or a
    vertex, or a center on a face's plane: on a watertight, consistently wound
    mesh each crossing counts exactly once, and the same input always gives
    the same signs (clnormals.concavity, kernels/concavity_signs.cl).  On an
    open mesh the parity still is that of the crossings, but "inside" has no
    meaning: expect signs to flip across the hole's shadow.  Vertices split
    along texture seams (same position, different index) are fine: a face at
    a vertex's position counts as touching the segment's start.

    Cost: brute force, every face against every vertex's segment: V x F
    exact tests at ~4 ns each on PoCL with 2 cores here (the 35k-vertex,
    70k-face bunny: ~10 s; spot, 2.9k x 5.9k: 0.1 s).  No acceleration
    structure (grid, BVH) is built, so beyond ~1e9 vertex-face pairs the
    time grows in proportion; the numpy backend is ~100x slower still.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces : (F, 3) int array_like, consistently wound; or a Topology
    center : (3,) float, default the centroid of the vertices
    backend, queue : as for vertex_normals
    out : (V,) int8 C-contiguous array to write into, optional

    Returns
    -------
    (V,) int8 of +1 / -1.
    """
    vertices, topology, _ = mesh_arguments(vertices, faces)
    center = validate.center(center, vertices)
    out = validate.output_or_new(out, (len(vertices),), dtype=np.int8, reads=(vertices,))
    return backends.get(backend, queue).concavity_signs(vertices, topology, center, out=out)


def implicit_normals(
    vertices,
    f: str,
    grad: str | None = None,
    params: dict | None = None,
    *,
    step=None,
    backend: str = "opencl",
    queue=None,
    out: np.ndarray | None = None,
):
    """Normals of a mesh close to an implicit surface f(p) = 0: the
    normalized gradient of f at each vertex, computed by an OpenCL kernel
    built once per expression (cached).

    Parameters
    ----------
    vertices : (V, 3) float array_like
    f : OpenCL C expression of type float in ``p`` (float3) and the
        parameters, e.g. ``"dot(p, p) - 1.0f"``; or a built-in: "sphere"
        (center, radius), "ellipsoid" (center, radii: axis-aligned), "plane"
        (point, normal), "cylinder" (point, axis, radius), "torus" (center,
        axis, major, minor)
    grad : OpenCL C expression of type float3, the gradient (optional; by
        default central differences of f with step ``step``)
    params : {name: float or 3 floats}, visible to the expressions as
        const float / float3 (a built-in's defaults fill the rest)
    step : central-difference step, default 1e-3 times the bounding-box
        diagonal of the vertices
    backend : "opencl" (default) or "numpy": the float64 central
        differences of a built-in's f (an OpenCL C expression or ``grad``
        needs OpenCL: ValueError)
    queue : as for vertex_normals
    out : (V, 3) float32 C-contiguous array to write into, optional

    Returns
    -------
    (V, 3) float32 unit rows; (0, 0, 0) where the gradient is zero or not
    finite.  A build error in an expression raises ImplicitExpressionError
    (a ValueError) with the expression and the compiler log.
    """
    vertices = validate.vertices(validate.vertices_of(vertices))
    surface = implicit.surface(f, grad, params)
    if step is None:
        diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0))) if len(vertices) else 0.0
        step = 1e-3 * diagonal if diagonal > 0 else 1e-3
    step = validate.positive_step(step)
    out = validate.output_or_new(out, vertices.shape, reads=(vertices,))
    return backends.get(backend, queue).implicit_normals(vertices, surface, step, out=out)


def approximation_error(
    vertices, faces, approx_normals, *, weighting: str = "area", bins: int = 18, backend: str = "opencl", queue=None
) -> dict:
    """Angular error of approximate normals against the mesh's own vertex
    normals, to judge whether an approximation is adequate.

    Parameters
    ----------
    vertices : (V, 3), faces : (F, 3) or a Topology; or a trimesh.Trimesh
        and None
    approx_normals : (V, 3) float, e.g. from sphere_normals
    weighting : of the mesh's vertex normals
    bins : histogram bins over [0, 180] degrees

    Returns
    -------
    dict: ``mean``, ``p50``, ``p95``, ``max`` (degrees), ``histogram``
    (counts) and ``bin_edges`` (degrees), ``compared`` (vertices where both
    normals are non-zero) and ``skipped`` (the others).
    """
    vertices, topology, _ = mesh_arguments(vertices, faces)
    approx = validate.vertices(approx_normals, "approx_normals")
    if approx.shape != vertices.shape:
        raise ValueError(f"approx_normals must have shape {vertices.shape}; found {approx.shape}")
    bins = validate.positive_integer(bins, "bins")
    mesh = vertex_normals(vertices, topology, weighting=weighting, backend=backend, queue=queue)
    both = np.any(mesh != 0, axis=1) & np.any(approx != 0, axis=1)
    error = metrics.angles_deg(approx[both], mesh[both])
    counts, edges = np.histogram(error, bins=bins, range=(0.0, 180.0))
    stats = {"mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0.0}
    if error.size:
        stats = {
            "mean": float(error.mean()),
            "p50": float(np.percentile(error, 50)),
            "p95": float(np.percentile(error, 95)),
            "max": float(error.max()),
        }
    return {
        **stats,
        "histogram": counts,
        "bin_edges": edges,
        "compared": int(both.sum()),
        "skipped": int((~both).sum()),
    }


def transform_normals(
    normals, matrix, *, backend: str = "opencl", queue=None, out: np.ndarray | None = None
) -> np.ndarray:
    """Normals of a transformed mesh without recomputing them: the inverse
    transpose of the matrix's 3x3 part, as ``normalize(det(M) M^-T n)`` (the
    cofactor matrix, defined for singular M too).  This is exactly how the
    area-weighted sums of a mesh transform, so the result equals the normals
    of the transformed mesh, with its faces kept: correct for non-uniform
    scale, and for reflections (det < 0), where the faces' winding turns
    over and the normals with it.

    Parameters
    ----------
    normals : (V, 3) float, or (K, V, 3) (one set per instance)
    matrix : (3, 3) or (4, 4) float (the 3x3 part is used), or (K, 3, 3) /
        (K, 4, 4), one per instance
    backend, queue : as for vertex_normals
    out : float32 C-contiguous array of the result's shape, optional

    Returns
    -------
    float32: normals' shape for one matrix; (K, V, 3) for K matrices.  Unit
    rows, or (0, 0, 0) for a zero normal or where a singular matrix maps
    a normal to zero.
    """
    matrices, batched = validate.matrices(matrix)
    array = np.asarray(normals)
    if array.ndim not in (2, 3) or array.shape[-1] != 3:
        raise ValueError(f"normals must have shape (V, 3) or (K, V, 3); found {array.shape}")
    flat = validate.vertices(array.reshape(-1, 3), "normals").reshape(array.shape)
    if array.ndim == 3 and batched and array.shape[0] != len(matrices):
        raise ValueError(f"normals has {array.shape[0]} instances but matrix has {len(matrices)}")
    if array.ndim == 3 and not batched:
        matrices = np.broadcast_to(matrices, (array.shape[0], 3, 3))
    shape = (len(matrices), *array.shape[-2:])
    one = not (batched or array.ndim == 3)  # the caller's shape is (V, 3): no instance axis
    out = validate.output_or_new(out, shape[1:] if one else shape, reads=(flat,))
    backends.get(backend, queue).transform_normals(flat, matrices, out=out[None] if one else out)
    return out
