"""What is wrong with a mesh, in numbers: ``diagnose(vertices, faces)``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import validate


@dataclass
class Diagnosis:
    """Counts and indices of a triangle mesh's defects.

    Attributes
    ----------
    n_vertices, n_faces : int
    degenerate_faces : (D,) int64, faces with a repeated index or zero area
    isolated_vertices : (I,) int64, vertices no face uses
    boundary_edges : (B, 2) int64, edges (a < b) with one face
    non_manifold_edges : (N, 2) int64, edges with more than two faces
    inconsistent_edges : (C, 2) int64, edges whose two faces traverse them
        in the same direction (their windings disagree)
    """

    n_vertices: int
    n_faces: int
    degenerate_faces: np.ndarray = field(repr=False)
    isolated_vertices: np.ndarray = field(repr=False)
    boundary_edges: np.ndarray = field(repr=False)
    non_manifold_edges: np.ndarray = field(repr=False)
    inconsistent_edges: np.ndarray = field(repr=False)

    @property
    def watertight(self) -> bool:
        """Every edge has exactly two faces, consistently wound."""
        return not (len(self.boundary_edges) or len(self.non_manifold_edges) or len(self.inconsistent_edges))

    def counts(self) -> dict[str, int]:
        return {
            "vertices": self.n_vertices,
            "faces": self.n_faces,
            "degenerate faces": len(self.degenerate_faces),
            "isolated vertices": len(self.isolated_vertices),
            "boundary edges": len(self.boundary_edges),
            "non-manifold edges": len(self.non_manifold_edges),
            "inconsistently wound edges": len(self.inconsistent_edges),
        }

    def __str__(self) -> str:
        return ", ".join(f"{value:,} {name}" for name, value in self.counts().items())


def diagnose(vertices, faces=None) -> Diagnosis:
    """Degenerate faces, isolated vertices, and boundary, non-manifold and
    inconsistently wound edges of a triangle mesh (vectorized: sorts, no
    Python loop over elements).

    Parameters
    ----------
    vertices : (V, 3) float array_like, or a trimesh.Trimesh (then omit faces)
    faces : (F, 3) int array_like

    Returns
    -------
    Diagnosis
    """
    vertices, faces = validate.split_mesh(vertices, faces, "faces")
    vertices = validate.positions(vertices)[0].astype(np.float64)  # zero area is scale-free
    faces = validate.faces(faces, len(vertices))  # int32: half the bytes of every index temporary below
    # in a fresh process (the command) each new temporary is page faults, so the passes reuse them
    p0, a, b = (np.take(vertices, faces[:, k], axis=0) for k in range(3))  # ~4x faster than vertices[...] here
    a -= p0
    b -= p0
    # the cross product's components, written out (np.cross was ~3x slower here);
    # zero exactly when the face has zero area
    cross_x = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    cross_y = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    cross_z = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    zero_area = (cross_x == 0) & (cross_y == 0) & (cross_z == 0)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    degenerate = np.flatnonzero(repeated | zero_area)
    used = np.zeros(len(vertices), bool)
    used[faces.ravel()] = True
    isolated = np.flatnonzero(~used)
    # directed edges of the faces that are not repeated-index triangles
    proper = faces[~repeated]
    heads, tails = proper.ravel(), proper[:, [1, 2, 0]].ravel()
    # one sort of (edge key, direction bit): runs of equal edge keys are the
    # edges, the bits in a run its forward half-edges (~3x faster here than
    # np.unique with its inverse)
    n = max(1, len(vertices))
    keys = np.minimum(heads, tails).astype(np.int64)
    keys *= n
    keys += np.maximum(heads, tails)
    keys <<= 1
    keys |= heads < tails
    keys.sort()
    edge_keys = keys >> 1
    starts = np.flatnonzero(np.r_[True, edge_keys[1:] != edge_keys[:-1]]) if keys.size else np.zeros(0, np.int64)
    count = np.diff(np.r_[starts, keys.size])
    # a two-face edge is wound consistently when its half-edges run opposite
    # ways: its two sorted keys differ in the direction bit; equal keys do not
    two = np.flatnonzero(count == 2)
    inconsistent = two[keys[starts[two]] == keys[starts[two] + 1]]

    def edges(runs: np.ndarray) -> np.ndarray:  # only the few edges reported are decoded
        return np.stack(np.divmod(edge_keys[starts[runs]], n), axis=1).astype(np.int64)

    return Diagnosis(
        n_vertices=len(vertices),
        n_faces=len(faces),
        degenerate_faces=degenerate,
        isolated_vertices=isolated,
        boundary_edges=edges(np.flatnonzero(count == 1)),
        non_manifold_edges=edges(np.flatnonzero(count > 2)),
        inconsistent_edges=edges(inconsistent),
    )
