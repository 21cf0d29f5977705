"""Float64 numpy implementation of every algorithm: the specification.

Each function here defines what the OpenCL kernels compute (DESIGN section
3); tests compare the kernels with it.  Inputs are used as given, in float64:
to compare with a float32 kernel, pass the same float32-rounded positions.

Notation: face f has corners k = 0, 1, 2 at vertices faces[f, k]; at corner k
``a = p[k+1] - p[k]``, ``b = p[k+2] - p[k]``; ``c_f = a x b`` is the same at
every corner; ``n_f = c_f / |c_f|`` (zero for a zero-area face) and
``A_f = |c_f| / 2``.
"""

from __future__ import annotations

import math

import numpy as np


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; zero rows stay zero."""
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norms, out=np.zeros_like(vectors), where=norms > 0)


def face_normals(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and face areas.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    normals : (F, 3) float64, ``c_f / |c_f|``; (0, 0, 0) for zero-area faces
    areas : (F,) float64, ``|c_f| / 2``
    """
    p = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    c = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return _unit_rows(c), 0.5 * np.linalg.norm(c, axis=1)


def corner_weights(vertices, faces, weighting: str = "area") -> np.ndarray:
    """The weight ``w_{f,k}`` of every corner (DESIGN section 3.1).

    Returns
    -------
    (F, 3) float64: 1 (uniform), A_f (area), theta = atan2(|a x b|, a . b)
    (angle), or sin(theta) / (|a| |b|) = |c_f| / (|a|^2 |b|^2) (max).  Every
    corner of a zero-area face has weight 0.
    """
    p = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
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


def vertex_normal_sums(vertices, faces, weighting: str = "area") -> tuple[np.ndarray, np.ndarray]:
    """Unnormalized weighted sums and their conditioning.

    Returns
    -------
    sums : (V, 3) float64, ``sum_{(f,k): faces[f,k] = v} w_{f,k} n_f``
    magnitudes : (V,) float64, ``sum |w_{f,k} n_f|``; ``magnitudes / |sums|``
        is the condition number kappa of the normalization (DESIGN section 2)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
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


def vertex_normals(vertices, faces, weighting: str = "area") -> np.ndarray:
    """Smooth vertex normals ``N_v = normalize(sum w_{f,k} n_f)``.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    weighting : "uniform", "area", "angle" or "max"

    Returns
    -------
    (V, 3) float64 unit rows; (0, 0, 0) where no face contributes.
    """
    sums, _ = vertex_normal_sums(vertices, faces, weighting)
    return _unit_rows(sums)


def condition_numbers(vertices, faces, weighting: str = "area") -> np.ndarray:
    """(V,) float64 kappa = sum|w n| / |sum w n|; inf where the sum is zero."""
    sums, magnitudes = vertex_normal_sums(vertices, faces, weighting)
    norms = np.linalg.norm(sums, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(norms > 0, magnitudes / norms, np.inf)


def seed_vertex_normals(vertices, faces, weighting: str = "uniform") -> np.ndarray:
    """The seed's first algorithm, literally: for each vertex, scan every
    triangle, and add the (weighted) normal of each one that uses the vertex.

    O(V * F) pure Python; a test oracle for small meshes only, written
    independently of the vectorized functions above.

    Returns
    -------
    (V, 3) float64
    """
    points = [tuple(float(x) for x in row) for row in np.asarray(vertices, dtype=np.float64)]
    triangles = [tuple(int(i) for i in row) for row in np.asarray(faces)]

    def sub(u, v):
        return (u[0] - v[0], u[1] - v[1], u[2] - v[2])

    def cross(u, v):
        return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    result = []
    for vertex in range(len(points)):
        total = [0.0, 0.0, 0.0]
        for triangle in triangles:
            for k in range(3):
                if triangle[k] != vertex:
                    continue
                p = points[triangle[k]]
                a = sub(points[triangle[(k + 1) % 3]], p)
                b = sub(points[triangle[(k + 2) % 3]], p)
                c = cross(a, b)
                length = math.sqrt(dot(c, c))
                if length == 0.0:
                    continue  # zero-area triangles contribute nothing
                if weighting == "uniform":
                    weight = 1.0
                elif weighting == "area":
                    weight = length / 2.0
                elif weighting == "angle":
                    weight = math.atan2(length, dot(a, b))
                else:  # max
                    weight = length / (dot(a, a) * dot(b, b))
                for axis in range(3):
                    total[axis] += weight * c[axis] / length
        norm = math.sqrt(dot(total, total))
        result.append([x / norm for x in total] if norm > 0.0 else [0.0, 0.0, 0.0])
    return np.array(result, dtype=np.float64).reshape(-1, 3)


def angles_deg(a, b) -> np.ndarray:
    """(n,) float64 angle in degrees between the rows of a and b (atan2, never acos)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)))


def agreement(normals, vertices, faces, weighting: str = "area", kappa_max: float = 100.0) -> dict:
    """Angular error of ``normals`` against this reference (DESIGN section 2).

    The reference runs in float64 on the same float32-rounded ``vertices``.
    Errors are measured at vertices whose sum is well conditioned
    (kappa <= kappa_max); ``unwritten_zero_mismatch`` counts vertices where
    exactly one of the two is the zero vector.

    Returns
    -------
    dict with max_deg, p99_deg, mean_deg (over well-conditioned vertices),
    well_conditioned (count), vertices (count), zero_mismatch (count)
    """
    vertices64 = np.asarray(vertices, np.float32).astype(np.float64)
    expected = vertex_normals(vertices64, faces, weighting)
    kappa = condition_numbers(vertices64, faces, weighting)
    good = kappa <= kappa_max
    error = angles_deg(np.asarray(normals)[good], expected[good])
    zero = ~np.any(np.asarray(normals) != 0, axis=1)
    return {
        "max_deg": float(error.max()) if error.size else 0.0,
        "p99_deg": float(np.percentile(error, 99)) if error.size else 0.0,
        "mean_deg": float(error.mean()) if error.size else 0.0,
        "well_conditioned": int(good.sum()),
        "vertices": len(expected),
        "zero_mismatch": int(np.sum(zero != ~np.any(expected != 0, axis=1))),
    }
