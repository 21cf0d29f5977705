"""The numpy backend: the float64 specification of every algorithm.

Each function here defines what the OpenCL kernels compute
(docs/algorithms.md gives the definitions in prose) and takes the same
arguments as its namesake in clnormals.backends.opencl: a Topology (or, for
convenience in tests, an (F, 3) int array of faces) or a Grid, the options,
and ``out=``.  Everything is computed in float64 from the inputs as given:
to compare with a float32 kernel, pass the same float32-rounded positions.
Without ``out`` a function returns float64 arrays (the specification's own
precision); with ``out`` (float32, as the public layer always passes) it
writes into it and returns it, exactly as the OpenCL backend does.

Notation: face f has corners k = 0, 1, 2 at vertices faces[f, k]; at corner k
``a = p[k+1] - p[k]``, ``b = p[k+2] - p[k]``; ``c_f = a x b`` is the same at
every corner; ``n_f = c_f / |c_f|`` (zero for a zero-area face) and
``A_f = |c_f| / 2``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from .. import concavity as _concavity
from .. import validate
from ..grid import Grid, grid_faces, heightfield_points
from ..implicit import BUILTINS, Surface
from ..topology import Topology


def _faces(topology) -> np.ndarray:
    """The (F, 3) faces of a Topology, or the faces array given."""
    return topology.faces if isinstance(topology, Topology) else np.asarray(topology)


def _into(result: np.ndarray, out: np.ndarray | None) -> np.ndarray:
    """``result`` itself, or written into ``out`` (cast to its dtype) and ``out``."""
    if out is None:
        return result
    out[...] = result
    return out


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; zero rows stay zero."""
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norms, out=np.zeros_like(vectors), where=norms > 0)


def face_normals(vertices, topology, *, out=None, areas_out=None) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and face areas.

    Parameters
    ----------
    vertices : (V, 3) float
    topology : Topology, or (F, 3) int faces
    out : (F, 3) array to write the normals into, optional
    areas_out : (F,) array to write the areas into, optional

    Returns
    -------
    normals : (F, 3) float64, ``c_f / |c_f|``; (0, 0, 0) for zero-area faces
    areas : (F,) float64, ``|c_f| / 2``
    """
    p = np.asarray(vertices, dtype=np.float64)[_faces(topology)]
    c = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return _into(_unit_rows(c), out), _into(0.5 * np.linalg.norm(c, axis=1), areas_out)


def corner_weights(vertices, faces, weighting: str = "area") -> np.ndarray:
    """The weight ``w_{f,k}`` of every corner (docs/algorithms.md).

    Returns
    -------
    (F, 3) float64: 1 (uniform), A_f (area), theta = atan2(|a x b|, a . b)
    (angle), or sin(theta) / (|a| |b|) = |c_f| / (|a|^2 |b|^2) (max).  Every
    corner of a zero-area face has weight 0.
    """
    p = np.asarray(vertices, dtype=np.float64)[_faces(faces)]
    a = np.roll(p, -1, axis=1) - p  # p[k+1] - p[k]
    b = np.roll(p, -2, axis=1) - p  # p[k+2] - p[k]
    cross = np.cross(a, b)
    len_c = np.linalg.norm(cross, axis=2)
    if weighting == "uniform":
        w = np.ones_like(len_c)
    elif weighting == "area":
        w = 0.5 * len_c
    elif weighting == "angle":
        w = np.arctan2(len_c, np.einsum("fkx,fkx->fk", a, b))
    elif weighting == "max":
        ab2 = np.einsum("fkx,fkx->fk", a, a) * np.einsum("fkx,fkx->fk", b, b)
        w = np.divide(len_c, ab2, out=np.zeros_like(len_c), where=ab2 > 0)
    else:
        raise ValueError(f"unknown weighting {weighting!r}")
    # zero-area faces contribute nothing, whatever the weighting
    zero_area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1) == 0
    w[zero_area] = 0.0
    return w


def vertex_normal_sums(vertices, topology, weighting: str = "area") -> tuple[np.ndarray, np.ndarray]:
    """Unnormalized weighted sums and their conditioning.

    Parameters
    ----------
    vertices : (V, 3) float
    topology : Topology, or (F, 3) int faces
    weighting : "uniform", "area", "angle" or "max"

    Returns
    -------
    sums : (V, 3) float64, ``sum_{(f,k): faces[f,k] = v} w_{f,k} n_f``
    magnitudes : (V,) float64, ``sum |w_{f,k} n_f|``; ``magnitudes / |sums|``
        is the condition number kappa of the normalization (docs/algorithms.md)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = _faces(topology)
    n_vertices = vertices.shape[0]
    normals, _ = face_normals(vertices, faces)
    w = corner_weights(vertices, faces, weighting)
    sums = np.zeros((n_vertices, 3))
    corner_vertex = faces.ravel()
    contributions = (w[:, :, None] * normals[:, None, :]).reshape(-1, 3)
    for axis in range(3):
        sums[:, axis] = np.bincount(corner_vertex, contributions[:, axis], minlength=n_vertices)
    magnitudes = np.bincount(corner_vertex, np.linalg.norm(contributions, axis=1), minlength=n_vertices)
    return sums, magnitudes


def vertex_normals(vertices, topology, weighting: str = "area", *, method: str = "auto", out=None) -> np.ndarray:
    """Smooth vertex normals ``N_v = normalize(sum w_{f,k} n_f)``.

    Parameters
    ----------
    vertices : (V, 3) float
    topology : Topology, or (F, 3) int faces
    weighting : "uniform", "area", "angle" or "max"
    method : accepted for the shared signature; the definition has one method
    out : (V, 3) array to write into, optional

    Returns
    -------
    (V, 3) float64 unit rows; (0, 0, 0) where no face contributes.
    """
    if not isinstance(topology, Topology):
        topology = validate.faces(topology, len(vertices))  # raw faces arrive with their range unchecked
    sums, _ = vertex_normal_sums(vertices, topology, weighting)
    return _into(_unit_rows(sums), out)


def grid_normals(frame, grid: Grid, weighting: str = "area", *, out=None) -> np.ndarray:
    """Vertex normals of a regular grid: by definition those of its triangle
    mesh (clnormals.grid: which diagonal, which wrap).

    A heightfield (``grid.spacing`` set) puts vertex (i, j) at
    ``(j dx, i dy, h[i, j])``.  A wrapped axis of a heightfield is periodic:
    the grid is extended by one periodic copy of a row (column) on each side,
    so that every original vertex sees its periodic neighbours one step
    away, and cropped back.

    Parameters
    ----------
    frame : (H, W, 3) float points, or (H, W) float heights when
        ``grid.spacing`` is set
    grid : Grid of shape (H, W)
    weighting : "uniform", "area", "angle" or "max"
    out : (H, W, 3) array to write into, optional

    Returns
    -------
    (H, W, 3) float64 unit rows; (0, 0, 0) where no triangle has area.
    """
    frame = np.asarray(frame, np.float64)
    if grid.spacing is None:
        faces = grid_faces(frame.shape[:2], grid.diagonal, grid.wrap)
        sums, _ = vertex_normal_sums(frame.reshape(-1, 3), faces, weighting)
        return _into(_unit_rows(sums).reshape(frame.shape), out)
    pad = tuple((1, 1) if wrapped else (0, 0) for wrapped in grid.wrap)
    points = heightfield_points(np.pad(frame, pad, mode="wrap"), grid.spacing)
    faces = grid_faces(points.shape[:2], grid.diagonal)
    sums, _ = vertex_normal_sums(points.reshape(-1, 3), faces, weighting)
    normals = _unit_rows(sums).reshape(points.shape)
    rows = slice(1, -1) if grid.wrap[0] else slice(None)
    columns = slice(1, -1) if grid.wrap[1] else slice(None)
    return _into(normals[rows, columns], out)


def corner_links(faces, n_vertices: int) -> np.ndarray:
    """Edge adjacency of corners, for the fan rule (docs/algorithms.md).

    Corner ``c = f * 3 + k`` at vertex v is the tail of the half-edge
    ``v -> faces[f, k+1]``.  When that edge's undirected edge has exactly two
    half-edges, in opposite directions (a manifold, consistently wound
    edge), ``links[c]`` is the corner at v of the other face; else -1.

    Returns
    -------
    (3F,) int64
    """
    faces = np.asarray(faces, dtype=np.int64)
    tails = faces.ravel()
    heads = np.roll(faces, -1, axis=1).ravel()
    keys = np.minimum(tails, heads) * max(n_vertices, 1) + np.maximum(tails, heads)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    links = np.full(tails.size, -1, dtype=np.int64)
    paired = np.flatnonzero(counts[inverse] == 2)
    # the two half-edges of each two-sided edge, side by side
    paired = paired[np.argsort(inverse[paired], kind="stable")].reshape(-1, 2)
    first, second = paired[:, 0], paired[:, 1]
    opposite = (tails[first] == heads[second]) & (heads[first] == tails[second]) & (tails[first] != heads[first])
    first, second = first[opposite], second[opposite]
    # corner at the tail of `first` in the face of `second`: that face's corner
    # after `second` (its head), and symmetrically
    links[first] = second // 3 * 3 + (second % 3 + 1) % 3
    links[second] = first // 3 * 3 + (first % 3 + 1) % 3
    return links


def _threshold(crease_angle: float) -> float:
    return math.cos(math.radians(crease_angle))


def corner_normal_details(vertices, topology, crease_angle: float, weighting: str = "area", rule: str = "cone") -> dict:
    """Crease-aware corner normals and how well each is determined.

    Corner (f, k) at vertex v sums ``w_{g,l} n_g`` over a set of corners
    (g, l) at v and is normalized; two faces are "smooth" to each other
    when ``n_f . n_g > cos(crease_angle)``:

    * cone: the corners at v whose face is smooth to f, and f itself;
    * fan: the corners at v connected to (f, k) by a chain of smooth,
      manifold, consistently wound edges (see ``corner_links``);
    * a corner of a zero-area face: every corner at v (the smooth normal).

    Returns
    -------
    dict with
    normals : (F, 3, 3) float64 unit rows (zero where the sum is zero)
    magnitude : (F, 3) float64, sum |w n| over the chosen set (0: no face
        contributes)
    kappa : (F, 3) float64, sum |w n| / |sum w n| over the chosen set
    margin : (F, 3) float64, the smallest |n_f . n_g - cos(crease_angle)|
        over the smooth/sharp decisions that chose the set (inf if none;
        faces with equal normals are not counted: they cannot change the
        direction): near 0, float32 rounding may decide differently
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(_faces(topology), dtype=np.int64).reshape(-1, 3)
    n_vertices, n_faces = vertices.shape[0], faces.shape[0]
    normals, _ = face_normals(vertices, faces)
    contributions = (corner_weights(vertices, faces, weighting)[:, :, None] * normals[:, None, :]).reshape(-1, 3)
    magnitudes = np.linalg.norm(contributions, axis=1)
    threshold = _threshold(crease_angle)
    corner_vertex = faces.ravel()
    corner_face = np.repeat(np.arange(n_faces), 3)
    sums = np.zeros((3 * n_faces, 3))
    total = np.zeros(3 * n_faces)
    margin = np.full(3 * n_faces, np.inf)

    if rule == "cone":
        for first, second in _corner_pairs(corner_vertex, n_vertices):
            f, g = corner_face[first], corner_face[second]
            dots = np.einsum("ij,ij->i", normals[f], normals[g])
            chosen = (f == g) | (dots > threshold)
            for axis in range(3):
                sums[:, axis] += np.bincount(first[chosen], contributions[second[chosen], axis], minlength=3 * n_faces)
            total += np.bincount(first[chosen], magnitudes[second[chosen]], minlength=3 * n_faces)
            decision = (f != g) & ~_parallel(dots)
            np.minimum.at(margin, first[decision], np.abs(dots[decision] - threshold))
    elif rule == "fan":
        links = corner_links(faces, n_vertices)
        linked = np.flatnonzero(links >= 0)
        dots = np.einsum("ij,ij->i", normals[corner_face[linked]], normals[corner_face[links[linked]]])
        smooth = dots > threshold
        graph = scipy.sparse.coo_matrix(
            (np.ones(int(smooth.sum()), np.int8), (linked[smooth], links[linked[smooth]])),
            shape=(3 * n_faces, 3 * n_faces),
        )
        _, fan = scipy.sparse.csgraph.connected_components(graph, directed=False)
        for axis in range(3):
            sums[:, axis] = np.bincount(fan, contributions[:, axis], minlength=3 * n_faces)[fan]
        total = np.bincount(fan, magnitudes, minlength=3 * n_faces)[fan]
        # every decision at the edge's two vertices (tail and head)
        vertex_margin = np.full(n_vertices, np.inf)
        decision = ~_parallel(dots)
        np.minimum.at(vertex_margin, corner_vertex[linked[decision]], np.abs(dots[decision] - threshold))
        margin = vertex_margin[corner_vertex]
    else:
        raise ValueError(f"unknown rule {rule!r}")

    # corners of zero-area faces: the smooth vertex normal
    smooth_sums, smooth_total = vertex_normal_sums(vertices, faces, weighting)
    degenerate = ~np.any(normals[corner_face] != 0, axis=1)
    sums[degenerate] = smooth_sums[corner_vertex[degenerate]]
    total[degenerate] = smooth_total[corner_vertex[degenerate]]
    margin[degenerate] = np.inf
    norms = np.linalg.norm(sums, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(norms > 0, total / norms, np.inf)
    return {
        "normals": _unit_rows(sums).reshape(n_faces, 3, 3),
        "magnitude": total.reshape(n_faces, 3),
        "kappa": kappa.reshape(n_faces, 3),
        "margin": margin.reshape(n_faces, 3),
    }


def _parallel(dots: np.ndarray) -> np.ndarray:
    """Pairs of (numerically) equal unit normals: whether such a face joins a
    set never changes the set's direction, so it is no real decision."""
    return dots > 1.0 - 1e-12


def _corner_pairs(corner_vertex: np.ndarray, n_vertices: int, chunk: int = 1 << 22):
    """Yield ``(first, second)`` int64 arrays: every ordered pair of corners
    at the same vertex (including each corner with itself), in chunks of
    about ``chunk`` pairs."""
    order = np.argsort(corner_vertex, kind="stable")
    counts = np.bincount(corner_vertex, minlength=n_vertices)
    starts = np.concatenate([[0], np.cumsum(counts)])
    row_length = counts[corner_vertex[order]]  # for each sorted position
    row_start = starts[corner_vertex[order]]
    pair_counts = np.cumsum(row_length)
    begin = 0
    while begin < order.size:
        end = int(np.searchsorted(pair_counts, pair_counts[begin] - row_length[begin] + chunk, side="right"))
        end = max(end, begin + 1)
        lengths = row_length[begin:end]
        first = np.repeat(order[begin:end], lengths)
        block_start = np.repeat(np.cumsum(lengths) - lengths, lengths)
        within = np.arange(first.size) - block_start
        second = order[np.repeat(row_start[begin:end], lengths) + within]
        yield first, second
        begin = end


def corner_normals(
    vertices, topology, crease_angle: float, weighting: str = "area", rule: str = "cone", *, out=None
) -> np.ndarray:
    """Crease-aware corner normals (see ``corner_normal_details``).

    Parameters
    ----------
    vertices : (V, 3) float
    topology : Topology, or (F, 3) int faces
    crease_angle : degrees; faces whose normals differ by more are not smoothed
    weighting : "uniform", "area", "angle" or "max"
    rule : "cone" or "fan"
    out : (F, 3, 3) array to write into, optional

    Returns
    -------
    (F, 3, 3) float64: row [f, k] is the normal of corner k of face f
    """
    return _into(corner_normal_details(vertices, topology, crease_angle, weighting, rule)["normals"], out)


# -- approximations (docs/algorithms.md) ----------------------------------------------


def sphere_normals(vertices, center, signs=None, *, out=None) -> np.ndarray:
    """(V, 3) float64 ``sign * normalize(p - center)``; zero at the center.

    vertices (V, 3) float, center (3,) float, signs (V,) of +1 / -1 or None
    (all +1); ``out``: a (V, 3) array to write into, optional."""
    directions = np.asarray(vertices, np.float64) - np.asarray(center, np.float64)
    if signs is not None:
        directions = directions * np.asarray(signs, np.float64)[:, None]
    return _into(_unit_rows(directions), out)


def cofactors(matrices) -> np.ndarray:
    """(K, 3, 3) float64 cofactor matrices det(M) M^-T of (K, 3, 3) matrices:
    rows r1 x r2, r2 x r0, r0 x r1 of M's rows (defined for singular M)."""
    m = np.asarray(matrices, np.float64)
    return np.stack([np.cross(m[:, 1], m[:, 2]), np.cross(m[:, 2], m[:, 0]), np.cross(m[:, 0], m[:, 1])], axis=1)


def transform_normals(normals, matrices, *, out=None) -> np.ndarray:
    """(K, V, 3) float64 normalize(det(M_k) M_k^-T n) for (K, 3, 3) matrices
    and (V, 3) normals (shared) or (K, V, 3) (one set per matrix); ``out``:
    a (K, V, 3) array to write into, optional."""
    c = cofactors(matrices)
    n = np.asarray(normals, np.float64)
    n = np.broadcast_to(n, (len(c), *n.shape[-2:]))
    result = np.stack([_unit_rows(n[k] @ c[k].T) for k in range(len(c))]) if len(c) else np.zeros((0, *n.shape[-2:]))
    return _into(result, out)


def concavity_signs(vertices, topology, center, *, out=None) -> np.ndarray:
    """(V,) int8: +1 where the open segment from the vertex to the center
    starts inside the solid: inside(center) XOR odd(crossings), decided
    exactly on the quantized mesh (clnormals.concavity).  ``out``: a (V,)
    int8 array to write into, optional."""
    faces = np.asarray(_faces(topology), np.int64)
    grid_points, grid_center = _concavity.quantize(vertices, center)
    corners = grid_points[faces]
    inside = _concavity.center_inside(grid_center, corners, faces)
    n_vertices = len(grid_points)
    rows = max(1, _PAIRS_PER_CHUNK // max(1, len(faces)))
    odd = np.zeros(n_vertices, bool)
    for start in range(0, n_vertices, rows):
        ids = np.arange(start, min(n_vertices, start + rows))
        hits = _concavity.segment_crossings(grid_points[ids], grid_center, corners, faces, skip_vertex=ids)
        odd[ids] = hits.sum(axis=1) % 2 == 1
    return _into(np.where(odd != inside, 1, -1).astype(np.int8), out)


_PAIRS_PER_CHUNK = 1 << 21
"""Vertex-face pairs tested at a time by concavity_signs (bounds its memory)."""


def _builtin_f(name: str, p: np.ndarray, params: dict) -> np.ndarray:
    """(n,) float64 value of a built-in implicit function (clnormals.implicit.BUILTINS)."""
    if name == "sphere":
        d = p - params["center"]
        return np.einsum("ij,ij->i", d, d) - params["radius"] ** 2
    if name == "ellipsoid":
        d = (p - params["center"]) / params["radii"]
        return np.einsum("ij,ij->i", d, d) - 1.0
    if name == "plane":
        return (p - params["point"]) @ params["normal"]
    if name == "cylinder":
        d = p - params["point"]
        w = d - np.outer(d @ params["axis"], params["axis"])
        return np.einsum("ij,ij->i", w, w) - params["radius"] ** 2
    if name == "torus":
        d = p - params["center"]
        h = d @ params["axis"]
        rho = np.linalg.norm(d - np.outer(h, params["axis"]), axis=1)
        return (rho - params["major"]) ** 2 + h**2 - params["minor"] ** 2
    raise ValueError(f"no numpy definition of the built-in {name!r}")


def implicit_normals(vertices, surface: Surface, step: float, *, out=None) -> np.ndarray:
    """Normalized central differences of a built-in implicit surface's f,
    ``g_i = f(p + step e_i) - f(p - step e_i)``, as the OpenCL kernel forms
    them (in float32) when no gradient expression is given.

    Parameters
    ----------
    vertices : (V, 3) float
    surface : clnormals.implicit.Surface of a built-in (``surface.builtin``
        set, ``surface.grad`` None): OpenCL C expressions have no numpy
        definition, so others raise ValueError
    step : the central-difference step
    out : (V, 3) array to write into, optional

    Returns
    -------
    (V, 3) float64 unit rows; (0, 0, 0) where the difference is zero or not finite.
    """
    if surface.builtin is None or surface.grad is not None:
        raise ValueError(
            'backend="numpy" evaluates the built-in surfaces with their central differences only '
            f"({', '.join(BUILTINS)}); an OpenCL C expression or gradient needs the OpenCL backend"
        )
    p = np.asarray(vertices, np.float64)
    g = np.empty_like(p)
    for axis in range(3):
        delta = np.zeros(3)
        delta[axis] = step
        with np.errstate(invalid="ignore", over="ignore"):
            g[:, axis] = _builtin_f(surface.builtin, p + delta, surface.params) - _builtin_f(
                surface.builtin, p - delta, surface.params
            )
    g[~np.isfinite(g).all(axis=1)] = 0.0
    return _into(_unit_rows(g), out)
