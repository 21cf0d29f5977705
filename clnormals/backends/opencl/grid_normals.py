"""OpenCL: normals of regular grids (kernels/grid_normals.cl)."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ...grid import Grid
from ...validate import DIAGONALS, WEIGHTINGS
from . import buffers
from .programs import kernels


def _kernels(context: cl.Context, grid: Grid, weighting: str) -> tuple[cl.Kernel, cl.Kernel]:
    """(interior kernel, edge kernel) for this grid's input kind and options."""
    prefix = "grid_normals" if grid.spacing is None else "grid_normals_heightfield"
    found = kernels(
        context,
        "grid_normals.cl",
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_DIAGONAL=DIAGONALS.index(grid.diagonal),
        CLN_WRAP_ROWS=int(grid.wrap[0]),
        CLN_WRAP_COLUMNS=int(grid.wrap[1]),
    )
    return found[f"{prefix}_interior"], found[f"{prefix}_edges"]


INTERIOR_GROUPS = (64, 8)
"""Group widths of the interior launches: as many columns as whole groups
of 64 allow, then of 8 (PoCL vectorizes 8 work-items at a time here); the
edge kernel takes the few columns left, at ~6x the cost per vertex."""


def interior_columns(width: int, local_limit: int) -> list[tuple[int, int, int]]:
    """(first column, number of columns, group width) of each interior
    launch, covering columns 1 .. n_interior of a grid of ``width`` columns;
    ``local_limit`` caps the group width (a power of two)."""
    launches, start, left = [], 1, max(0, width - 2)
    for group in INTERIOR_GROUPS:
        group = min(group, local_limit)
        count = left // group * group
        if count:
            launches.append((start, count, group))
            start, left = start + count, left - count
    return launches


def interior_rows(grid: Grid) -> tuple[int, int]:
    """(first row, number of rows) of the interior kernel: every row when
    rows wrap, else 1 .. H - 2."""
    height = grid.shape[0]
    return (0, height) if grid.wrap[0] else (1, max(0, height - 2))


def enqueue_grid_normals(
    queue: cl.CommandQueue, grid: Grid, frame: cl.Buffer, normals: cl.Buffer, *, weighting: str, wait_for=None
) -> list[cl.Event]:
    """Enqueue the grid kernels: the interior vertices, then the others
    (kernels/grid_normals.cl says which are which).

    frame : (H * W * 3) float32 points, or (H * W) float32 heights for a grid
        with a spacing (device buffer, row-major)
    normals : (H * W * 3) float32 (device buffer, output)
    Returns the events to wait for.
    """
    height, width = grid.shape
    interior, edges = _kernels(queue.context, grid, weighting)
    buffers.poison(queue, normals, 12 * grid.n_vertices)
    # a power of two that both kernels can run with on this device
    local = min(buffers.fitting_local_size(kernel, queue.device) for kernel in (interior, edges))
    row_start, n_rows = interior_rows(grid)
    columns = interior_columns(width, local) if n_rows else []
    n_interior = sum(count for _, count, _ in columns)
    sizes = (np.int32(height), np.int32(width))
    spacing = () if grid.spacing is None else tuple(np.float32(step) for step in grid.spacing)

    def padded(n: int) -> int:
        return -(-n // local) * local

    launches = [  # (kernel, arguments after the sizes, global size, local size)
        (interior, (np.int32(start), np.int32(row_start)), (count, n_rows), (group, 1))
        for start, count, group in columns
    ]
    # the edge columns of every row, then the interior columns of the rows the interior kernel left
    n_edge = height * (width - n_interior) + (2 * n_interior if n_rows < height else 0)
    launches.append((edges, (np.int32(n_interior), np.int32(n_edge)), (padded(n_edge),), (local,)))
    return [
        buffers.launch(
            kernel, queue, size, frame, normals, *sizes, *arguments, *spacing, local_size=local_size, wait_for=wait_for
        )
        for kernel, arguments, size, local_size in launches
    ]


def grid_normals(
    frame: np.ndarray, grid: Grid, weighting: str, *, queue: cl.CommandQueue, out: np.ndarray | None = None
) -> np.ndarray:
    """Normals of a grid on OpenCL.

    Parameters
    ----------
    frame : (H, W, 3) float32 points, or (H, W) float32 heights when
        ``grid.spacing`` is set; validated, C-contiguous
    grid : Grid of shape (H, W)
    weighting : one of WEIGHTINGS
    out : (H, W, 3) float32 C-contiguous array to write, validated; or None

    Returns
    -------
    (H, W, 3) float32: unit rows, or (0, 0, 0) where no triangle has area
    """
    result = np.empty((*grid.shape, 3), np.float32) if out is None else out
    positions, uploaded = buffers.upload(queue, frame)
    output = buffers.HostOutput(queue, result)
    events = enqueue_grid_normals(queue, grid, positions, output.buffer, weighting=weighting, wait_for=uploaded)
    return output.fetch(events)
