"""Test oracles and fixtures, written independently of the library: the
seed's literal O(n^2) algorithms, analytic gradients of the built-in
implicit surfaces, generalized winding numbers, and points on or near those
surfaces.  Nothing in clnormals imports this module."""

from __future__ import annotations

import math

import numpy as np


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norms, out=np.zeros_like(vectors), where=norms > 0)


def _threshold(crease_angle: float) -> float:
    return math.cos(math.radians(crease_angle))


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


def seed_soup_normals(triangles, crease_angle: float) -> np.ndarray:
    """The seed's thresholded, area-weighted algorithm on an un-indexed
    triangle list, literally: for every corner i, scan every corner j of the
    list; when j sits at the same position as i and its triangle's normal
    is within the threshold of the normal of i's own triangle (``i // 3``),
    add the area-weighted normal of j's triangle.  i's own triangle is
    always added; a corner of a zero-area triangle takes the plain area
    sum at its position.

    O(n^2) pure Python; a test oracle for small soups only.

    Parameters
    ----------
    triangles : (T, 3, 3) float
    crease_angle : degrees; the seed's epsilon is cos(crease_angle)

    Returns
    -------
    (T, 3, 3) float64
    """
    corners = [tuple(float(x) for x in row) for row in np.asarray(triangles, dtype=np.float64).reshape(-1, 3)]
    epsilon = _threshold(crease_angle)

    def cross(u, v):
        return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])

    def area_normal(t):  # c / 2 = area * unit normal
        p0, p1, p2 = corners[3 * t], corners[3 * t + 1], corners[3 * t + 2]
        c = cross(tuple(p1[a] - p0[a] for a in range(3)), tuple(p2[a] - p0[a] for a in range(3)))
        return tuple(x / 2.0 for x in c)

    def unit(u):
        length = math.sqrt(sum(x * x for x in u))
        return tuple(x / length for x in u) if length > 0 else (0.0, 0.0, 0.0)

    result = []
    for i in range(len(corners)):
        own = unit(area_normal(i // 3))
        total = [0.0, 0.0, 0.0]
        for j in range(len(corners)):
            if corners[j] != corners[i]:
                continue
            weighted = area_normal(j // 3)
            if own != (0.0, 0.0, 0.0) and j // 3 != i // 3:
                if sum(a * b for a, b in zip(own, unit(weighted), strict=True)) <= epsilon:
                    continue
            for axis in range(3):
                total[axis] += weighted[axis]
        result.append(unit(total))
    return np.array(result, dtype=np.float64).reshape(-1, 3, 3)


def implicit_gradients(name: str, points, params: dict) -> np.ndarray:
    """(V, 3) float64 analytic unit gradients of a built-in implicit surface
    (clnormals.implicit.BUILTINS), for testing the kernels against."""
    p = np.asarray(points, np.float64)
    if name == "sphere":
        g = 2 * (p - params["center"])
    elif name == "ellipsoid":
        g = 2 * (p - params["center"]) / np.asarray(params["radii"]) ** 2
    elif name == "plane":
        g = np.broadcast_to(params["normal"], p.shape)
    elif name == "cylinder":
        d = p - params["point"]
        g = 2 * (d - np.outer(d @ params["axis"], params["axis"]))
    elif name == "torus":
        d = p - params["center"]
        h = d @ params["axis"]
        w = d - np.outer(h, params["axis"])
        rho = np.linalg.norm(w, axis=1)
        g = 2 * (rho - params["major"])[:, None] * w / rho[:, None] + 2 * np.outer(h, params["axis"])
    else:
        raise ValueError(f"no analytic gradient for {name!r}")
    return _unit_rows(np.asarray(g, np.float64))


def winding_numbers(points, vertices, faces, chunk: int = 1 << 21) -> np.ndarray:
    """(N,) float64 generalized winding numbers (Jacobson et al. 2013: the
    solid angles of the faces seen from each point, over 4 pi; van Oosterom
    and Strackee's formula): ~1 inside a closed, outward-wound mesh, ~0
    outside.  An independent inside test for checking concavity_signs."""
    points = np.asarray(points, np.float64)
    corners = np.asarray(vertices, np.float64)[np.asarray(faces)]
    result = np.zeros(len(points))
    rows = max(1, chunk // max(1, len(corners)))
    for start in range(0, len(points), rows):
        q = points[start : start + rows, None, None, :]
        a, b, c = (corners[None, :, k, :] - q[:, :, 0, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        dots = np.einsum("nfi,nfi->nf", a, b) * lc + np.einsum("nfi,nfi->nf", b, c) * la
        dots += np.einsum("nfi,nfi->nf", c, a) * lb
        result[start : start + rows] = 2 * np.arctan2(det, la * lb * lc + dots).sum(axis=1) / (4 * np.pi)
    return result


def implicit_surface_points(name: str, params: dict, n: int = 2000, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """(n, 3) float64 points on (or, with ``noise``, near) a built-in implicit
    surface with resolved parameters: what a mesh close to it looks like."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if name == "sphere":
        points = params["center"] + params["radius"] * u
    elif name == "ellipsoid":
        points = params["center"] + np.asarray(params["radii"]) * u
    elif name in ("plane", "cylinder", "torus"):
        axis = np.asarray(params["normal" if name == "plane" else "axis"], np.float64)
        side = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        side /= np.linalg.norm(side)
        other = np.cross(axis, side)
        a, b = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n)
        ring = np.outer(np.cos(a), side) + np.outer(np.sin(a), other)
        if name == "plane":
            points = params["point"] + rng.uniform(-2, 2, (n, 1)) * side + rng.uniform(-2, 2, (n, 1)) * other
        elif name == "cylinder":
            points = params["point"] + params["radius"] * ring + np.outer(rng.uniform(-2, 2, n), axis)
        else:
            tube = np.cos(b)[:, None] * ring + np.sin(b)[:, None] * axis
            points = params["center"] + params["major"] * ring + params["minor"] * tube
    else:
        raise ValueError(f"no surface sampler for {name!r}")
    return points + noise * rng.standard_normal(points.shape)
