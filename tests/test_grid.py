"""Regular grids: grid_normals equals vertex_normals of grid_to_mesh for every
weighting, boundary and wrap included; analytic truths (planes, heightfield
gradients, cylinders); heightfields; pipelines of deforming grids; bad input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import clnormals
from clnormals import metrics
from clnormals.backends import numpy as specification
from clnormals.grid import Grid, grid_faces

from .helpers import angles_deg, assert_directions_agree, assert_matches_reference, assert_unit_or_zero

WRAPS = [(False, False), (True, False), (False, True), (True, True)]


def random_grid(shape, kind: str, seed: int) -> np.ndarray:
    """(H, W, 3) float32 grid points: "flat" (a tilted plane), "noisy" (a
    jittered wavy sheet), "folded" (a sheet folded over on itself) or
    "collapsed" (noisy, with some quads collapsed to one point)."""
    rng = np.random.default_rng(seed)
    height, width = shape
    i, j = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    if kind == "flat":
        points = np.stack([j, i, 0.3 * j - 0.2 * i], axis=-1)
    elif kind == "folded":
        fold = np.abs(j - width / 2)  # the two halves meet along a sharp fold
        points = np.stack([fold, i, 0.5 * j + 0.1 * np.sin(i)], axis=-1)
    else:
        points = np.stack([j, i, np.sin(0.3 * j) * np.cos(0.2 * i)], axis=-1)
        points += 0.2 * rng.standard_normal(points.shape)
        if kind == "collapsed":
            for _ in range(max(1, height * width // 50)):
                a, b = rng.integers(0, max(1, height - 1)), rng.integers(0, max(1, width - 1))
                points[a : a + 2, b : b + 2] = points[a, b]
    return points.astype(np.float32)


def wraps_for(shape):
    return [wrap for wrap in WRAPS if (not wrap[0] or shape[0] >= 3) and (not wrap[1] or shape[1] >= 3)]


def test_faces_of_a_small_grid_are_as_documented():
    # 2 x 3 grid: vertex (i, j) is 3 i + j
    assert grid_faces((2, 3), "main").tolist() == [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]]
    assert grid_faces((2, 3), "anti").tolist() == [[0, 1, 3], [1, 4, 3], [1, 2, 4], [2, 5, 4]]
    # wrapping the columns adds the quad between column 2 and column 0
    assert grid_faces((2, 3), "main", (False, True)).tolist()[-2:] == [[2, 0, 3], [2, 3, 5]]
    assert len(grid_faces((4, 5), "main", (True, True))) == 2 * 4 * 5
    assert len(grid_faces((1, 7))) == 0 and len(grid_faces((1, 1))) == 0
    # x growing with j and y with i faces +z
    flat = random_grid((3, 4), "flat", 0) * np.float32([1, 1, 0])
    for diagonal in clnormals.DIAGONALS:
        normals = specification.face_normals(flat.reshape(-1, 3).astype(np.float64), grid_faces((3, 4), diagonal))[0]
        assert np.allclose(normals, [0, 0, 1])


@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
@pytest.mark.parametrize("diagonal", clnormals.DIAGONALS)
@pytest.mark.parametrize("kind", ["flat", "noisy", "folded", "collapsed"])
@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (2, 2), (3, 3), (13, 511), (70, 131)])
def test_grid_equals_the_mesh_path(shape, kind, diagonal, weighting, queue):
    points = random_grid(shape, kind, seed=shape[0] * shape[1])
    for wrap in wraps_for(shape):
        normals = clnormals.grid_normals(points, weighting=weighting, diagonal=diagonal, wrap=wrap, queue=queue)
        assert normals.shape == (*shape, 3)
        vertices, faces = clnormals.grid_to_mesh(points, diagonal=diagonal, wrap=wrap)
        mesh_path = clnormals.vertex_normals(vertices, clnormals.Topology(faces, len(vertices)), weighting=weighting)
        flat = normals.reshape(-1, 3)
        assert_matches_reference(flat, vertices, faces, weighting)
        # the two OpenCL paths agree with each other where the sum is well conditioned
        kappa = metrics.condition_numbers(vertices.astype(np.float64), faces, weighting)
        good = kappa <= 100
        assert_directions_agree(flat[good], mesh_path[good], 0.01)


@pytest.mark.slow
def test_a_large_grid_equals_the_mesh_path(queue):
    points = random_grid((1000, 1000), "collapsed", seed=5)
    vertices, faces = clnormals.grid_to_mesh(points)
    topology = clnormals.Topology(faces, len(vertices))
    for weighting in clnormals.WEIGHTINGS:
        normals = clnormals.grid_normals(points, weighting=weighting, queue=queue).reshape(-1, 3)
        mesh_path = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)
        assert_unit_or_zero(normals)
        kappa = metrics.condition_numbers(vertices.astype(np.float64), faces, weighting)
        good = kappa <= 100
        assert good.mean() > 0.99
        assert_directions_agree(normals[good], mesh_path[good], 0.01)
        if weighting == "area":
            assert_matches_reference(normals, vertices, faces, weighting)


@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
@pytest.mark.parametrize("diagonal", clnormals.DIAGONALS)
def test_a_plane_has_its_normal_everywhere(weighting, diagonal, queue):
    u, v = np.array([1.0, 0.2, 0.5]), np.array([-0.3, 1.0, 0.4])
    i, j = np.meshgrid(np.arange(17.0), np.arange(90.0), indexing="ij")
    points = (j[..., None] * u + i[..., None] * v + [3.0, -2.0, 7.0]).astype(np.float32)
    expected = np.cross(u, v) / np.linalg.norm(np.cross(u, v))
    normals = clnormals.grid_normals(points, weighting=weighting, diagonal=diagonal, queue=queue)
    assert angles_deg(normals.reshape(-1, 3), np.broadcast_to(expected, (points.size // 3, 3))).max() < 1e-3


def sine_surface(n: int):
    """Heights of f(x, y) = sin(x) cos(y) on [0, pi] x [0, pi] (n x n), the
    spacing, and the exact unit normals (-f_x, -f_y, 1) / |.|."""
    x = np.linspace(0.0, np.pi, n)
    xx, yy = np.meshgrid(x, x, indexing="xy")  # rows along y, columns along x
    heights = np.sin(xx) * np.cos(yy)
    gradient = np.stack([-np.cos(xx) * np.cos(yy), np.sin(xx) * np.sin(yy), np.ones_like(xx)], axis=-1)
    return heights, (x[1] - x[0], x[1] - x[0]), gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)


@pytest.mark.parametrize("diagonal", clnormals.DIAGONALS)
def test_heightfield_normals_converge_to_the_analytic_gradient(diagonal, queue):
    interior, everywhere = [], []
    for n in (33, 65, 129, 257):
        heights, spacing, exact = sine_surface(n)
        normals = clnormals.heightfield_normals(heights, spacing, diagonal=diagonal, queue=queue)
        error = angles_deg(normals.reshape(-1, 3), exact.reshape(-1, 3)).reshape(n, n)
        interior.append(error[1:-1, 1:-1].max())
        everywhere.append(error.max())
    # the 6-triangle fan of an interior vertex is centrally symmetric: central
    # differences, second order; boundary vertices are one-sided, first order
    assert all(a / b > 3.0 for a, b in itertools.pairwise(interior)), interior
    assert all(a / b > 1.7 for a, b in itertools.pairwise(everywhere)), everywhere
    assert interior[-1] < 0.01


@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
@pytest.mark.parametrize("diagonal", clnormals.DIAGONALS)
def test_heightfields_equal_their_points_and_the_reference(weighting, diagonal, queue):
    rng = np.random.default_rng(3)
    for shape in [(1, 1), (1, 6), (2, 2), (5, 130), (77, 9)]:
        heights = rng.standard_normal(shape).astype(np.float32)
        spacing = (0.7, 1.3)
        for wrap in wraps_for(shape):
            normals = clnormals.heightfield_normals(heights, spacing, weighting=weighting, diagonal=diagonal, wrap=wrap)
            grid = Grid(shape, diagonal=diagonal, wrap=wrap, spacing=spacing)
            expected = specification.grid_normals(heights, grid, weighting)
            assert_unit_or_zero(normals.reshape(-1, 3))
            assert_directions_agree(normals.reshape(-1, 3), expected.reshape(-1, 3), 0.01)
            if wrap == (False, False):
                points = clnormals.grid.heightfield_points(heights, spacing)
                as_points = clnormals.grid_normals(points, weighting=weighting, diagonal=diagonal)
                assert_directions_agree(normals.reshape(-1, 3), as_points.reshape(-1, 3), 0.01)


def test_a_wrapped_heightfield_is_periodic(queue):
    heights = np.random.default_rng(4).standard_normal((20, 70)).astype(np.float32)
    periodic = clnormals.heightfield_normals(heights, (0.5, 0.25), wrap=(True, True), queue=queue)
    tiled = clnormals.heightfield_normals(np.tile(heights, (3, 3)), (0.5, 0.25), queue=queue)
    assert np.allclose(periodic, tiled[20:40, 70:140], atol=1e-6, rtol=0)


@pytest.mark.parametrize("diagonal", clnormals.DIAGONALS)
@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
def test_a_wrapped_cylinder_has_radial_normals(weighting, diagonal, queue):
    n_around, n_along = 48, 12
    theta = 2 * np.pi * np.arange(n_around) / n_around
    z = np.linspace(0.0, 3.0, n_along)
    tt, zz = np.meshgrid(theta, z, indexing="xy")  # rows along z, columns around
    points = np.stack([np.cos(tt), np.sin(tt), zz], axis=-1).astype(np.float32)
    normals = clnormals.grid_normals(points, weighting=weighting, diagonal=diagonal, wrap=(False, True), queue=queue)
    radial = np.stack([np.cos(tt), np.sin(tt), np.zeros_like(tt)], axis=-1)
    error = angles_deg(normals.reshape(-1, 3), radial.reshape(-1, 3)).reshape(n_along, n_around)
    assert error[1:-1].max() < 1e-3  # interior rows: symmetric fans, exactly radial
    # the first and last rows see one side only: horizontal, within the fan's asymmetry
    assert np.abs(normals[[0, -1], :, 2]).max() < 1e-6
    assert error[[0, -1]].max() < np.degrees(2 * np.pi / n_around) / 2


def test_degenerate_grids_give_zero_or_unit_rows_never_nan(queue):
    assert np.array_equal(clnormals.grid_normals(np.ones((1, 1, 3)), queue=queue), np.zeros((1, 1, 3), np.float32))
    assert not clnormals.grid_normals(random_grid((1, 40), "noisy", 1), queue=queue).any()
    collapsed = np.zeros((6, 7, 3), np.float32)
    assert not clnormals.grid_normals(collapsed, queue=queue).any()
    assert not clnormals.heightfield_normals(np.zeros((1, 1)), queue=queue).any()
    assert np.allclose(clnormals.heightfield_normals(np.zeros((4, 3)), queue=queue), [0, 0, 1])


def test_results_are_deterministic_and_out_is_written(queue):
    points = random_grid((300, 301), "collapsed", 9)
    first = clnormals.grid_normals(points, weighting="angle", queue=queue)
    out = np.full_like(first, np.nan)
    assert clnormals.grid_normals(points, weighting="angle", queue=queue, out=out) is out
    assert np.array_equal(first, out)
    heights = points[..., 2].copy()
    assert np.array_equal(
        clnormals.heightfield_normals(heights, queue=queue), clnormals.heightfield_normals(heights, queue=queue)
    )
    numpy_out = np.empty_like(first)
    assert clnormals.grid_normals(points, backend="numpy", out=numpy_out) is numpy_out


def test_deforming_grids_go_through_the_pipeline(queue):
    base = random_grid((40, 150), "noisy", 6)
    frames = [base + np.float32(0.3 * np.sin(0.4 * t)) * np.sin(base[..., :1] * 0.2 + t) for t in range(12)]
    grid = clnormals.Grid((40, 150), diagonal="anti", wrap=(False, True))
    with clnormals.NormalsPipeline(grid, weighting="max", queue=queue) as pipe:
        for frame, normals in zip(frames, pipe.map(frames), strict=True):
            expected = clnormals.grid_normals(frame, weighting="max", diagonal="anti", wrap=(False, True))
            assert np.array_equal(normals, expected)
    batch = clnormals.vertex_normals_batch(np.stack(frames), grid, weighting="max", queue=queue)
    assert batch.shape == (12, 40, 150, 3) and np.array_equal(batch[5], pipe_result(frames[5], grid, "max"))
    heights = [frame[..., 2] for frame in frames]
    terrain = clnormals.Grid((40, 150), spacing=(1.0, 0.5), wrap=(True, True))
    with clnormals.NormalsPipeline(terrain, queue=queue) as pipe:
        for frame, normals in zip(heights, pipe.map(heights), strict=True):
            expected = clnormals.heightfield_normals(frame, (1.0, 0.5), wrap=(True, True))
            assert np.array_equal(normals, expected)
        with pytest.raises(ValueError, match=r"shape \(40, 150\)"):
            pipe.submit(frames[0])
        bad = heights[0].copy()
        bad[3, 4] = np.nan
        with pytest.raises(ValueError, match=r"heights\[3, 4\]"):
            pipe.submit(bad)
    with pytest.raises(ValueError, match="crease_angle must be None"):
        clnormals.NormalsPipeline(grid, crease_angle=30.0)


def pipe_result(frame, grid, weighting):
    return clnormals.grid_normals(frame, weighting=weighting, diagonal=grid.diagonal, wrap=grid.wrap)


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda: clnormals.grid_normals(np.zeros((4, 3))), ValueError, r"shape \(H, W, 3\)"),
        (lambda: clnormals.grid_normals(np.zeros((0, 3, 3))), ValueError, "at least one row"),
        (lambda: clnormals.grid_normals(np.full((2, 2, 3), np.nan)), ValueError, "finite"),
        (lambda: clnormals.grid_normals(np.zeros((2, 5, 3)), wrap=(True, False)), ValueError, "at least 3"),
        (lambda: clnormals.grid_normals(np.zeros((3, 3, 3)), wrap=True), TypeError, r"\(bool, bool\)"),
        (lambda: clnormals.grid_normals(np.zeros((3, 3, 3)), diagonal="left"), ValueError, "diagonal must be"),
        (lambda: clnormals.grid_normals(np.zeros((3, 3, 3)), weighting="mean"), ValueError, "weighting"),
        (
            lambda: clnormals.grid_normals(np.zeros((3, 3, 3)), out=np.zeros((3, 3), np.float32)),
            ValueError,
            "out must have",
        ),
        (lambda: clnormals.heightfield_normals(np.zeros((3, 3, 3))), ValueError, r"shape \(H, W\)"),
        (lambda: clnormals.heightfield_normals(np.zeros((3, 3)), (0.0, 1.0)), ValueError, "spacing dx"),
        (lambda: clnormals.heightfield_normals(np.zeros((3, 3)), (1.0, -2.0)), ValueError, "spacing dy"),
        (lambda: clnormals.heightfield_normals(np.zeros((3, 3)), 1.0), TypeError, r"\(dx, dy\)"),
        (lambda: clnormals.heightfield_normals(np.array([[1.0, np.inf]])), ValueError, r"heights\[0, 1\]"),
        (lambda: clnormals.heightfield_normals(np.ones((2, 2), bool)), TypeError, "real numbers"),
        (lambda: clnormals.Grid((3,)), TypeError, r"shape must be \(H, W\)"),
        (lambda: clnormals.Grid((0, 5)), ValueError, "at least one row"),
        (lambda: clnormals.Grid((70000, 70000)), ValueError, "at most"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_grid_objects():
    grid = Grid((4, 5), diagonal="anti", wrap=(True, 0), spacing=(1, 2))
    assert grid.shape == (4, 5) and grid.wrap == (True, False) and grid.spacing == (1.0, 2.0)
    assert grid.frame_shape == (4, 5) and Grid((4, 5)).frame_shape == (4, 5, 3)
    assert grid == Grid((4, 5), diagonal="anti", wrap=(True, False), spacing=(1.0, 2.0)) and len({grid, grid}) == 1
    assert "anti" in repr(grid) and grid.n_vertices == 20 and grid.faces().shape == (2 * 4 * 4, 3)
