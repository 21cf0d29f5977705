r"""Regular grids (terrain, heightfields, cloth): normals without an adjacency
list (docs/algorithms.md).

A grid has H rows and W columns of vertices; vertex (i, j) is row i, column
j, and vertex number ``i * W + j`` of the equivalent triangle mesh.  Quad
(i, j) joins the vertices (i, j), (i, j + 1), (i + 1, j + 1), (i + 1, j) and
is split into two triangles along one of its diagonals::

        diagonal="main"                 diagonal="anti"
    (i+1,j) ---- (i+1,j+1)          (i+1,j) ---- (i+1,j+1)
       |      /      |                 |  \         |
       |    /        |                 |    \       |
       |  /          |                 |      \     |
     (i,j) ------ (i,j+1)            (i,j) ------ (i,j+1)

    main: (i,j) (i,j+1) (i+1,j+1)  and  (i,j) (i+1,j+1) (i+1,j)
    anti: (i,j) (i,j+1) (i+1,j)    and  (i,j+1) (i+1,j+1) (i+1,j)

Both are wound so that a grid whose x grows with j and y with i (an image's
columns and rows, ``heightfield_normals``) faces +z.  Every vertex then lies
in at most 6 triangles (v, n_k, n_k+1) over its 6 neighbours n_0..n_5 in
counter-clockwise order (``NEIGHBOURS``); a triangle exists exactly when both
its neighbours are in the grid, so the kernels need no index buffer.

``wrap=(rows, columns)`` joins the last row to the first (a tube around the
rows' direction), the last column to the first, or both (a torus): the
quads between them exist too.  A wrapped axis needs at least 3 vertices (with
2, the joining quads would be the others reversed).
"""

from __future__ import annotations

import numpy as np

from . import validate

NEIGHBOURS = {
    "main": ((0, 1), (1, 1), (1, 0), (0, -1), (-1, -1), (-1, 0)),
    "anti": ((0, 1), (1, 0), (1, -1), (0, -1), (-1, 0), (-1, 1)),
}
"""(di, dj) of the 6 neighbours of a vertex, counter-clockwise: its
triangles are (v, n_k, n_(k+1) mod 6) whenever both neighbours exist."""


class Grid:
    """The connectivity of an H x W grid of vertices: sizes, quad split and
    wrap.  Nothing is stored per vertex; pass it to ``NormalsPipeline`` for
    deforming grids (frames of (H, W, 3) points, or of (H, W) heights when
    ``spacing`` is given).

    Parameters
    ----------
    shape : (H, W), H, W >= 1, H * W < 2**31
    diagonal : "main" (default) or "anti" (see the module docstring)
    wrap : (bool, bool), join the last row to the first / the last column to
        the first; a wrapped axis needs at least 3 vertices
    spacing : None (frames are points), or (dx, dy) > 0 (frames are heights:
        vertex (i, j) at (j dx, i dy, h[i, j]); a wrapped axis is periodic)
    """

    def __init__(self, shape, *, diagonal: str = "main", wrap=(False, False), spacing=None):
        self.shape = validate.grid_shape(shape)
        self.diagonal = validate.diagonal(diagonal)
        self.wrap = validate.wrap(wrap, self.shape)
        self.spacing = None if spacing is None else validate.spacing(spacing)

    def with_spacing(self, spacing: tuple[float, float]) -> Grid:
        """The same grid with another spacing (a heightfield frame scaled
        together with its spacing: validate.grid_heights)."""
        if spacing == self.spacing:
            return self
        return Grid(self.shape, diagonal=self.diagonal, wrap=self.wrap, spacing=spacing)

    @property
    def n_vertices(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def frame_shape(self) -> tuple[int, ...]:
        """(H, W, 3) points, or (H, W) heights for a grid with a spacing."""
        return self.shape if self.spacing is not None else (*self.shape, 3)

    def faces(self) -> np.ndarray:
        """(F, 3) int32 triangles of the equivalent mesh, two per quad, quads
        in row-major order: F = 2 (H - 1 + wrap_rows) (W - 1 + wrap_cols)."""
        return grid_faces(self.shape, self.diagonal, self.wrap)

    def __eq__(self, other) -> bool:
        return isinstance(other, Grid) and (self.shape, self.diagonal, self.wrap, self.spacing) == (
            other.shape,
            other.diagonal,
            other.wrap,
            other.spacing,
        )

    def __hash__(self) -> int:
        return hash((self.shape, self.diagonal, self.wrap, self.spacing))

    def __repr__(self) -> str:
        spacing = "" if self.spacing is None else f", spacing={self.spacing}"
        return f"Grid({self.shape}, diagonal={self.diagonal!r}, wrap={self.wrap}{spacing})"


def grid_faces(shape, diagonal: str = "main", wrap=(False, False)) -> np.ndarray:
    """(F, 3) int32 triangles of an H x W grid (see the module docstring);
    no Python loop over quads."""
    height, width = shape
    rows = np.arange(height - 1 + wrap[0])
    columns = np.arange(width - 1 + wrap[1])
    i, j = (a.ravel() for a in np.meshgrid(rows, columns, indexing="ij"))
    i1, j1 = (i + 1) % height, (j + 1) % width
    a, b, c, d = i * width + j, i * width + j1, i1 * width + j1, i1 * width + j
    if diagonal == "main":
        first, second = (a, b, c), (a, c, d)
    else:
        first, second = (a, b, d), (b, c, d)
    faces = np.empty((len(a), 2, 3), np.int32)
    faces[:, 0] = np.column_stack(first)
    faces[:, 1] = np.column_stack(second)
    return faces.reshape(-1, 3)


def heightfield_points(heights: np.ndarray, spacing) -> np.ndarray:
    """(H, W, 3) points (j dx, i dy, h[i, j]) of a heightfield, in the dtype
    of ``heights`` (float64 for the numpy backend)."""
    height, width = heights.shape
    dx, dy = spacing
    points = np.empty((height, width, 3), heights.dtype)
    points[..., 0] = np.arange(width, dtype=heights.dtype) * heights.dtype.type(dx)
    points[..., 1] = (np.arange(height, dtype=heights.dtype) * heights.dtype.type(dy))[:, None]
    points[..., 2] = heights
    return points


def grid_to_mesh(points, *, diagonal: str = "main", wrap=(False, False)) -> tuple[np.ndarray, np.ndarray]:
    """The triangle mesh of a grid, so that for every weighting
    ``grid_normals(P) == vertex_normals(*grid_to_mesh(P))`` to float32
    precision.

    Parameters
    ----------
    points : (H, W, 3) float array_like
    diagonal, wrap : as for Grid

    Returns
    -------
    vertices : (H W, 3) float32, vertex (i, j) at row i W + j
    faces : (F, 3) int32 (``Grid.faces``)
    """
    points = validate.grid_points(points)
    grid = Grid(points.shape[:2], diagonal=diagonal, wrap=wrap)
    return points.reshape(-1, 3), grid.faces()
