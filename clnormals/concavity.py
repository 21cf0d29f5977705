"""Exact segment-crossing parity on a quantized copy of a mesh: the
definition behind ``concavity_signs`` (docs/algorithms.md), shared by both
backends.

Points are snapped to an integer grid of 2**19 steps across the bounding box
of the vertices and the center, so every orientation test is an exact int64
determinant.  Ties (a segment through an edge or a vertex, a center on a
face's plane) are broken by symbolic perturbation, as kernels/
concavity_signs.cl documents; the float64-free integer arithmetic makes the
OpenCL kernel and this module agree bit for bit.
"""

from __future__ import annotations

import numpy as np

GRID_STEPS = 2**19
"""Integer steps across the largest extent of the bounding box: snapping
moves a point by at most 2**-20 (~1e-6) of that extent.  Differences of
grid points are below 2**19 (2**20 for the far point), so every determinant
below is below 3 * 2**20 * 2**39 < 2**62: exact in int64."""

FAR_POINT = np.array([2**19 + 1931, 2**19 + 1013, 2**19 + 523], np.int64)
"""The far end of the ray that decides whether the center is inside: just
outside the grid's box (so its differences stay below 2**20), in a
direction no mesh is likely to line up with exactly (ties are broken
exactly anyway)."""


def quantize(vertices: np.ndarray, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) int64 grid points of the vertices and (3,) of the center, in
    [0, GRID_STEPS]."""
    points = np.vstack([np.asarray(vertices, np.float64), np.asarray(center, np.float64)[None]])
    low = points.min(axis=0)
    extent = float((points.max(axis=0) - low).max())
    scale = GRID_STEPS / extent if extent > 0 else 0.0
    grid = np.rint((points - low) * scale).astype(np.int64)
    return grid[:-1], grid[-1]


def _sign(x: np.ndarray) -> np.ndarray:
    return np.sign(x).astype(np.int8)


def _perturbed_sign(x, y, z) -> np.ndarray:
    """Sign of (x, y, z) . (e, e^2, e^3) for an infinitesimal e > 0."""
    return np.where(x != 0, _sign(x), np.where(y != 0, _sign(y), _sign(z))).astype(np.int8)


def segment_crossings(starts, end, corners, faces, skip_vertex=None) -> np.ndarray:
    """Whether each open segment starts[n] -> end crosses each triangle.

    Parameters
    ----------
    starts : (N, 3) int64 grid points
    end : (3,) or (N, 3) int64
    corners : (F, 3, 3) int64, the triangles' grid points
    faces : (F, 3) int, their vertex indices (for the index tie rule)
    skip_vertex : (N,) int or None: triangles with this vertex are not
        counted for that segment (the segment is open at its start)

    Returns
    -------
    (N, F) bool
    """
    a = np.asarray(starts, np.int64)[:, None, :]
    b = np.broadcast_to(np.asarray(end, np.int64), np.shape(starts))[:, None, :]
    p, q, r = (np.asarray(corners, np.int64)[None, :, k, :] for k in range(3))
    normal = np.cross(q - p, r - p)  # (1, F, 3)
    side_b = _sign(np.sum((b - p) * normal, axis=-1))
    side_b = np.where(side_b != 0, side_b, _perturbed_sign(normal[..., 0], normal[..., 1], normal[..., 2]))
    side_a = _sign(np.sum((a - p) * normal, axis=-1))
    side_a = np.where(side_a != 0, side_a, side_b)  # the start nudged towards the end
    across = (side_b != 0) & (side_a != side_b)  # a zero-area triangle has side_b == 0
    direction = b - a
    edges = [p - a, q - a, r - a]
    signs = []
    for k in range(3):
        nxt = (k + 1) % 3
        cross = np.cross(edges[k], edges[nxt])
        s = _sign(np.sum(direction * cross, axis=-1))
        s = np.where(s != 0, s, _perturbed_sign(cross[..., 0], cross[..., 1], cross[..., 2]))
        tie = np.where(faces[None, :, k] < faces[None, :, nxt], 1, -1).astype(np.int8)
        signs.append(np.where(s != 0, s, tie))
    hit = across & (signs[0] == signs[1]) & (signs[1] == signs[2])
    if skip_vertex is not None:
        hit &= ~(faces[None, :, :] == np.asarray(skip_vertex)[:, None, None]).any(axis=2)
    return hit


def center_inside(grid_center: np.ndarray, corners: np.ndarray, faces: np.ndarray) -> bool:
    """Parity of the crossings of the ray from the center to FAR_POINT."""
    hits = segment_crossings(grid_center[None], FAR_POINT, corners, faces)
    return bool(int(hits.sum()) % 2)
