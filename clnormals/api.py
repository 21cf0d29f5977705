"""Public functions on meshes and grids: validate, look up the backend, call.

``backend="opencl"`` (default) runs the kernels in kernels/ on an OpenCL
device; ``backend="numpy"`` runs the float64 specification
(clnormals.backends.numpy) on the same float32-rounded positions and returns
float32.  There is no silent fallback: without an OpenCL device the OpenCL
backend raises ``NoDeviceError``, which explains how to get one.
"""

from __future__ import annotations

import numpy as np

from . import backends, validate
from .grid import Grid
from .topology import Topology
from .validate import BACKENDS
from .weld import weld

__all__ = [
    "BACKENDS",
    "corner_normals",
    "face_normals",
    "grid_normals",
    "heightfield_normals",
    "soup_normals",
    "vertex_normals",
]


def mesh_arguments(vertices, faces_or_topology) -> tuple[np.ndarray, Topology, int]:
    """Validated ``(positions (V, 3) float32, Topology, exponent)`` from
    ``(vertices, faces or Topology)`` or ``(trimesh.Trimesh, None)``: the
    positions perhaps centred and multiplied by ``2**exponent``
    (validate.positions).  A Topology made here keeps the caller's order (a
    one-off call would not repay reordering)."""
    raw_vertices, raw_faces = validate.split_mesh(vertices, faces_or_topology)
    vertices, exponent = validate.positions(raw_vertices)
    if isinstance(raw_faces, Topology):
        return vertices, validate.matches(raw_faces, vertices.shape[0]), exponent
    return vertices, Topology(raw_faces, vertices.shape[0], reorder=None), exponent


def _checked_where_read(backend, operation: str, raw_vertices, raw_faces, out, shape_of, *options, **keywords):
    """``(normals, out)``: ``operation``'s normals from ``backend``'s
    ``{operation}_unchecked`` (clnormals.backends), which checks the
    positions' range where its kernels read them, for float32 C-contiguous
    (V, 3) positions, as given, with a Topology; ``normals`` None where the
    backend offers no such path, the call does not qualify, or the check
    failed.  ``out`` is validated (shape ``shape_of(topology)``) or made here
    once the call qualifies, and returned for the usual path to reuse."""
    run = getattr(backend, f"{operation}_unchecked", None)
    positions = validate.plain_float32_rows(raw_vertices)
    if run is None or positions is None or not isinstance(raw_faces, Topology):
        return None, out
    topology = validate.matches(raw_faces, positions.shape[0])
    out = validate.output_or_new(out, shape_of(topology), reads=(positions,))
    normals = run(positions, topology, *options, out=out, **keywords)
    return (out if normals is not None else None), out


def face_normals(
    vertices,
    faces=None,
    *,
    backend: str = "opencl",
    queue=None,
    return_areas: bool = False,
    out: np.ndarray | None = None,
    areas_out: np.ndarray | None = None,
):
    """Unit normal (and optionally area) of every face.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces : (F, 3) int array_like, counter-clockwise; or a Topology
    backend : "opencl" or "numpy"
    queue : pyopencl.CommandQueue, optional (default device otherwise)
    return_areas : also return the areas
    out : (F, 3) float32 C-contiguous array, optional: the normals are
        written into it and it is returned
    areas_out : (F,) float32 C-contiguous array for the areas, optional

    Returns
    -------
    normals : (F, 3) float32, ``c / |c|`` with ``c = (p1 - p0) x (p2 - p0)``;
        (0, 0, 0) for a zero-area face
    areas : (F,) float32, ``|c| / 2`` in the caller's units (only with
        ``return_areas=True``): an area beyond float32's range is inf, one
        below it 0 (the normals are computed in a scaled frame and hold)
    """
    vertices, topology, exponent = mesh_arguments(vertices, faces)
    out = validate.output_or_new(out, (topology.n_faces, 3), reads=(vertices,))
    areas_out = validate.output_or_new(areas_out, (topology.n_faces,), "areas_out", reads=(vertices, out))
    normals, areas = backends.get(backend, queue).face_normals(vertices, topology, out=out, areas_out=areas_out)
    if exponent:  # back to the caller's units: exact, unless the area is outside float32's range
        with np.errstate(over="ignore", under="ignore"):
            np.ldexp(areas, -2 * exponent, out=areas)
    return (normals, areas) if return_areas else normals


def vertex_normals(
    vertices,
    faces_or_topology=None,
    *,
    weighting: str = "area",
    backend: str = "opencl",
    queue=None,
    method: str = "auto",
    out: np.ndarray | None = None,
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
    backend : "opencl" (default) or "numpy" (float64 specification)
    queue : pyopencl.CommandQueue, optional (default device otherwise)
    method : OpenCL only: "clusters" (the Topology's cluster layout: each
        triangle computed once per cluster in local memory; the layout is
        built on first use), "ring" (each vertex's one-ring of neighbours in
        fan order: the fastest where neighbours have near ids, as after
        ``reorder_mesh(..., method="rcm")``, and slow where they are
        scattered), "fused" (one kernel over per-vertex face pairs),
        "gather" (face kernel, then a CSR gather), "stream" (CPU devices:
        face streams summed into per-thread accumulators, no adjacency
        built), or "auto" (default): with area or uniform weighting, on a
        device where it was measured faster (PoCL's CPU device on LLVM 14 or
        15: PyPI's 3.0, Debian 12's 3.1), for a Topology of
        2**18 vertices or more whose faces join near ids (as after
        ``reorder_mesh``) "ring", otherwise for a Topology "clusters" from
        its second call on, its first call a
        per-vertex kernel with the same bits and no layout to build; for raw
        faces "stream" on a CPU device
        and "gather" elsewhere (a one-off call would not repay building an
        adjacency).  All compute the same definition (results differ in the
        last bits only); the same call on the same device always gives the
        same bits.
    out : (V, 3) float32 C-contiguous array, optional: written and returned
        instead of a new array (sharing no memory with ``vertices``).  On a
        ValueError for non-finite positions its contents are unspecified:
        float32 positions on a Topology's cluster layout are checked by the
        kernel that reads them, and the error comes after it ran.

    Returns
    -------
    (V, 3) float32, C-contiguous, in the caller's vertex order: unit rows, or
    (0, 0, 0) for a vertex with no face of non-zero area.
    """
    raw_vertices, raw_faces = validate.split_mesh(vertices, faces_or_topology)
    weighting = validate.weighting(weighting)
    method = validate.method(method)
    chosen = backends.get(backend, queue)
    normals, out = _checked_where_read(
        chosen, "vertex_normals", raw_vertices, raw_faces, out, lambda t: (t.n_vertices, 3), weighting, method=method
    )
    if normals is not None:
        return normals
    vertices, _ = validate.positions(raw_vertices)
    if isinstance(raw_faces, Topology):
        faces = validate.matches(raw_faces, vertices.shape[0])
    else:  # kept as given: the backend checks the index range in its own pass
        faces = validate.face_array(raw_faces)
    out = validate.output_or_new(out, (vertices.shape[0], 3), reads=(vertices, faces))
    return chosen.vertex_normals(vertices, faces, weighting, method=method, out=out)


def corner_normals(
    vertices,
    faces_or_topology=None,
    *,
    crease_angle: float = 30.0,
    weighting: str = "area",
    rule: str = "cone",
    backend: str = "opencl",
    queue=None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Crease-aware normals, one per corner (docs/algorithms.md).

    Two faces are smooth to each other when their normals differ by at most
    ``crease_angle``, i.e. ``n_f . n_g > cos(crease_angle)`` (the seed's
    threshold epsilon is ``cos(crease_angle)``).  Corner k of face f, at
    vertex v, is the normalized weighted sum ``sum w n_g`` over:

    * ``rule="cone"`` (the seed's rule; libigl's): every face g at v smooth
      to f, and f itself;
    * ``rule="fan"`` (Blender's and VTK's): the faces at v reached from f by
      crossing smooth edges; an edge is sharp when its faces are not smooth,
      when it has other than two faces, or when their windings disagree.
      Faces that are not edge-connected are never mixed.

    A corner of a zero-area face takes its vertex's smooth normal.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces_or_topology : (F, 3) int array_like, or a Topology (reused: its
        adjacency stays on the device)
    crease_angle : degrees in [0, 180] (default 30, as Blender and VTK); 0
        gives every corner its face normal, 180 the smooth normals
    weighting : "area" (default), "angle", "uniform" or "max", as for
        vertex_normals
    rule : "cone" (default) or "fan"
    backend : "opencl" (default) or "numpy" (float64 specification)
    queue : pyopencl.CommandQueue, optional
    out : (F, 3, 3) float32 C-contiguous array, optional: written and
        returned instead of a new array (in a loop this saves allocating,
        and the operating system zeroing, 36 bytes per face per call); it
        shares no memory with ``vertices``, and on a ValueError for
        non-finite positions its contents are unspecified (as for
        vertex_normals)

    Returns
    -------
    (F, 3, 3) float32, C-contiguous: row [f, k] is the normal of corner k of
    face f; unit rows, or (0, 0, 0) where no face contributes.
    """
    raw_vertices, raw_faces = validate.split_mesh(vertices, faces_or_topology)
    crease_angle = validate.crease_angle(crease_angle)
    weighting = validate.weighting(weighting)
    rule = validate.rule(rule)
    chosen = backends.get(backend, queue)
    normals, out = _checked_where_read(
        chosen,
        "corner_normals",
        raw_vertices,
        raw_faces,
        out,
        lambda t: (t.n_faces, 3, 3),
        crease_angle,
        weighting,
        rule,
    )
    if normals is not None:
        return normals
    vertices, topology, _ = mesh_arguments(raw_vertices, raw_faces)
    out = validate.output_or_new(out, (topology.n_faces, 3, 3), reads=(vertices,))
    return chosen.corner_normals(vertices, topology, crease_angle, weighting, rule, out=out)


def soup_normals(
    triangles,
    *,
    crease_angle: float | None = None,
    weighting: str = "area",
    rule: str = "cone",
    tolerance: float = 0.0,
    backend: str = "opencl",
    queue=None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Normals of an un-indexed triangle list (an STL-style soup), one per
    input corner (docs/algorithms.md).

    Corners at the same position share a vertex (see ``weld``; the caller's
    array is not changed).  Then each corner gets its vertex's smooth normal
    (``crease_angle=None``) or its crease-aware corner normal (see
    ``corner_normals``).  With ``tolerance > 0`` normals are computed on the
    welded positions (each point moved to its group's representative).

    ``crease_angle`` defaults to None, unlike ``corner_normals``' 30: here
    None selects the other operation (smooth normals, the seed's default for
    soups), which ``corner_normals`` has as ``vertex_normals``.

    Parameters
    ----------
    triangles : (T, 3, 3) or (3T, 3) float array_like; corner k of triangle t
        at ``[t, k]`` (or row ``3 t + k``), counter-clockwise
    crease_angle : None (fully smooth, default) or degrees in [0, 180]
    weighting, rule, backend, queue : as for ``corner_normals``
    tolerance : welding tolerance, a fraction of the bounding-box diagonal
    out : float32 C-contiguous array of the input's shape, optional

    Returns
    -------
    float32 array of the input's shape: the normal of every input corner
    """
    shape, corners = validate.triangles(triangles)
    weighting = validate.weighting(weighting)
    rule = validate.rule(rule)
    if crease_angle is not None:
        crease_angle = validate.crease_angle(crease_angle)
    out = validate.output_or_new(out, shape)  # the kernels read welded copies of the corners
    points, index = weld(corners, tolerance)
    faces = index.reshape(-1, 3)
    if crease_angle is None:
        smooth = vertex_normals(points, faces, weighting=weighting, backend=backend, queue=queue)
        np.take(smooth, index, axis=0, out=out.reshape(-1, 3))
    else:
        corner_normals(
            points,
            faces,
            crease_angle=crease_angle,
            weighting=weighting,
            rule=rule,
            backend=backend,
            queue=queue,
            out=out.reshape(-1, 3, 3),
        )
    return out


def grid_normals(
    points,
    *,
    weighting: str = "area",
    wrap=(False, False),
    diagonal: str = "main",
    backend: str = "opencl",
    queue=None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Smooth vertex normals of a regular grid of points (terrain, cloth,
    parametric patches), with no adjacency list (docs/algorithms.md).

    Each quad (i, j), (i, j+1), (i+1, j+1), (i+1, j) is split into two
    triangles along ``diagonal`` (see clnormals.grid); the result equals
    ``vertex_normals(*grid_to_mesh(points, diagonal=..., wrap=...))`` for every
    weighting, boundary and wrapped vertices included, to float32 precision.

    Parameters
    ----------
    points : (H, W, 3) float array_like, vertex (i, j) at ``points[i, j]``;
        a grid whose x grows with j and y with i faces +z
    weighting : "area" (default), "angle", "uniform" or "max"
    wrap : (bool, bool): join the last row to the first (a tube), the last
        column to the first, or both (a torus); a wrapped axis needs >= 3
        vertices
    diagonal : "main" (along (i, j)-(i+1, j+1), default) or "anti"
    backend : "opencl" (default) or "numpy" (float64 specification)
    queue : pyopencl.CommandQueue, optional
    out : (H, W, 3) float32 C-contiguous array, optional: written and
        returned instead of a new array (in a loop this saves allocating it,
        and the operating system zeroing its pages, each call)

    Returns
    -------
    (H, W, 3) float32, C-contiguous: unit rows, or (0, 0, 0) where no
    triangle has area (a 1 x N grid, collapsed quads).
    """
    points = validate.grid_points(points)
    grid = Grid(points.shape[:2], diagonal=diagonal, wrap=wrap)
    return _grid(points, grid, weighting, backend, queue, out)


def heightfield_normals(
    heights,
    spacing=(1.0, 1.0),
    *,
    weighting: str = "area",
    wrap=(False, False),
    diagonal: str = "main",
    backend: str = "opencl",
    queue=None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Smooth vertex normals of a heightfield z = h[i, j] on a regular grid.

    Vertex (i, j) is at ``(j dx, i dy, h[i, j])`` (columns along x, rows
    along y, as an image), triangulated as ``grid_normals``; normals face +z.
    Only the heights are read (4 bytes per vertex): edges are formed from
    the spacing and height differences, so precision does not depend on the
    distance from the origin.  A wrapped axis is periodic (a tileable
    terrain): its first and last rows (columns) are neighbours one step apart.

    Parameters
    ----------
    heights : (H, W) float array_like
    spacing : (dx, dy), the distance between columns and between rows, > 0
    weighting, wrap, diagonal, backend, queue, out : as for ``grid_normals``

    Returns
    -------
    (H, W, 3) float32, C-contiguous unit rows (a 1 x 1 grid gives (0, 0, 0)).
    """
    heights, scaled = validate.grid_heights(heights, validate.spacing(spacing))
    grid = Grid(heights.shape, diagonal=diagonal, wrap=wrap, spacing=scaled)
    return _grid(heights, grid, weighting, backend, queue, out)


def _grid(frame: np.ndarray, grid: Grid, weighting: str, backend: str, queue, out) -> np.ndarray:
    weighting = validate.weighting(weighting)
    out = validate.output_or_new(out, (*grid.shape, 3), reads=(frame,))
    return backends.get(backend, queue).grid_normals(frame, grid, weighting, out=out)
