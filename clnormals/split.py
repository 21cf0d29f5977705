"""Corner normals to an export-ready indexed mesh (docs/algorithms.md)."""

from __future__ import annotations

import numpy as np

from . import validate


def split_vertices(vertices, faces=None, corner_normals=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One vertex per distinct (vertex, normal) pair: the fewest vertices
    that carry the corner normals exactly (for glTF, OBJ or PLY export).

    Normals are compared bit for bit (with -0.0 equal to +0.0).  Vertices
    that no face uses are dropped.

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces : (F, 3) int array_like
    corner_normals : (F, 3, 3) float array_like, e.g. from ``corner_normals``
        (required)

    Returns
    -------
    new_vertices : (U, 3), ``vertices[source]`` (the caller's dtype when it
        is floating, else float32)
    new_normals : (U, 3) float32
    new_faces : (F, 3) int32, the same triangles (windings kept) over the new
        vertices; corner k of face f has normal ``new_normals[new_faces[f, k]]``
    source : (U,) int32, the original vertex of each new vertex; new vertices
        are sorted by source, then by normal
    """
    vertices, faces = validate.split_mesh(vertices, faces, "faces")
    if corner_normals is None:
        raise TypeError("corner_normals is required")
    raw = np.asarray(vertices)
    positions = validate.vertices(raw)
    faces = validate.faces(faces, positions.shape[0])
    normals = np.asarray(corner_normals)
    if normals.shape != (faces.shape[0], 3, 3):
        raise ValueError(f"corner_normals must have shape (F, 3, 3) = {(faces.shape[0], 3, 3)}; found {normals.shape}")
    normals = validate.vertices(normals.reshape(-1, 3), "corner_normals") + np.float32(0.0)  # -0.0 -> +0.0
    corner_vertex = faces.ravel()
    bits = normals.view(np.uint32)
    order = np.lexsort((bits[:, 2], bits[:, 1], bits[:, 0], corner_vertex))
    keys = np.column_stack([corner_vertex[order], bits[order]])
    starts = np.ones(order.size, dtype=bool)
    starts[1:] = np.any(keys[1:] != keys[:-1], axis=1)
    new_index = np.empty(order.size, dtype=np.int32)
    new_index[order] = np.cumsum(starts, dtype=np.int32) - 1
    first = order[starts]
    source = corner_vertex[first].astype(np.int32)
    kept = raw if np.issubdtype(raw.dtype, np.floating) else positions
    return (
        np.ascontiguousarray(kept[source]),
        np.ascontiguousarray(normals[first]),
        new_index.reshape(-1, 3),
        source,
    )
