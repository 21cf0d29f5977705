"""Any finite coordinates (docs/algorithms.md, "Scale and offset"): meshes
scaled from 1e-38 to 1e38 and moved up to 1e12 of their own extents from the
origin give the reference's normals on the same centred, rounded positions,
and the original mesh's normals where float64 still resolves it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import clnormals
from clnormals import validate
from clnormals.metrics import angles_deg

from .helpers import (
    REAL_MESHES,
    assert_corners_match_reference,
    assert_matches_reference,
    assert_unit_or_zero,
    load_real_mesh,
    procedural_mesh,
)

SCALES = (1e-38, 1e-30, 1e-20, 1e-10, 1.0, 1e10, 1e20, 1e30, 1e38)
OFFSETS = (0.0, 1e3, 1e6, 1e9, 1e12)
"""Offsets in units of the mesh's extent, along (1, -0.7, 0.4)."""

DIRECTION = np.array([1.0, -0.7, 0.4])


def moved(vertices: np.ndarray, scale: float, offset: float) -> np.ndarray:
    """float64 ``vertices`` fitted into a unit box, moved ``offset`` extents
    along DIRECTION, then scaled by ``scale``."""
    vertices = np.asarray(vertices, np.float64)
    extent = float(np.ptp(vertices, axis=0).max())
    unit = (vertices - vertices.min(axis=0)) / extent
    return (unit + offset * DIRECTION) * scale


def original_normals(vertices, faces) -> np.ndarray:
    """The reference's normals of the unmoved, unscaled mesh (unit box)."""
    return clnormals.vertex_normals(moved(vertices, 1.0, 0.0), faces, backend="numpy")


@pytest.mark.parametrize("offset", OFFSETS)
@pytest.mark.parametrize("scale", SCALES)
def test_procedural_mesh_at_any_scale_and_offset(scale, offset, queue):
    vertices, faces = procedural_mesh(1280, seed=3)
    given = moved(vertices, scale, offset)
    positions, _ = validate.positions(given)
    for weighting in clnormals.WEIGHTINGS:
        normals = clnormals.vertex_normals(given, faces, weighting=weighting, queue=queue)
        assert_matches_reference(normals, positions, faces, weighting)
    # float64 keeps ~2**-53 of the offset: up to 1e9 extents that is below
    # float32's own resolution of the mesh, and the original normals hold
    if offset <= 1e9:
        normals = clnormals.vertex_normals(given, faces, queue=queue)
        error = angles_deg(normals, original_normals(vertices, faces))
        assert error.max() < 0.05, f"{error.max():.3g} deg from the unmoved mesh"


@pytest.mark.skipif(not REAL_MESHES, reason="no ../shared/meshes")
@pytest.mark.parametrize("name", ["stanford-bunny.obj", "fandisk.obj", "cow.obj"])
@pytest.mark.parametrize(("scale", "offset"), [(1e-38, 0.0), (1e38, 0.0), (1e-20, 1e6), (1e20, 1e9), (1.0, 1e12)])
def test_real_meshes_at_extreme_scales_and_offsets(name, scale, offset, queue):
    mesh = load_real_mesh(name)
    faces = np.asarray(mesh.faces)
    given = moved(mesh.vertices, scale, offset)
    positions, _ = validate.positions(given)
    normals = clnormals.vertex_normals(given, faces, weighting="angle", queue=queue)
    assert_matches_reference(normals, positions, faces, "angle")
    corners = clnormals.corner_normals(given, faces, crease_angle=30.0, queue=queue)
    assert_corners_match_reference(corners, positions, faces, 30.0, "area", "cone")
    if offset <= 1e9:
        error = angles_deg(normals, clnormals.vertex_normals(moved(mesh.vertices, 1, 0), faces, weighting="angle"))
        assert np.percentile(error, 99) < 0.01


def test_positions_frame():
    rng = np.random.default_rng(0)
    points = rng.standard_normal((500, 3))
    # within the safe range: the float32 rounding itself, no centring, no scaling
    same, exponent = validate.positions(points)
    assert exponent == 0 and np.array_equal(same, points.astype(np.float32))
    float32 = points.astype(np.float32)
    assert validate.positions(float32)[0] is float32  # no copy
    # out of range: an exact power of two brings the largest magnitude into [0.5, 1)
    for scale in (2.0**-100, 2.0**100):
        scaled, exponent = validate.positions(float32 * np.float32(scale))
        assert np.array_equal(scaled, np.ldexp(float32 * np.float32(scale), exponent))
        assert 0.5 <= np.abs(scaled).max() < 1
    # far from the origin (float64): centred before rounding, nothing lost to float32
    far = points + 6.4e9
    centred, exponent = validate.positions(far)
    assert np.abs(centred).max() < 100
    assert np.allclose(np.diff(centred, axis=0), np.diff(points, axis=0), atol=1e-5)
    # float64 beyond float32's range is finite input, scaled before rounding
    huge, exponent = validate.positions(points * 1e300)
    assert np.isfinite(huge).all() and exponent < -900


def test_tiny_meshes_are_not_degenerate(queue):
    sphere = trimesh.creation.icosphere(subdivisions=3)
    expected = clnormals.vertex_normals(sphere.vertices, sphere.faces, queue=queue)
    for scale in (1e-20, 1e-22, 1e-30, 1e-40, 1e-300):
        vertices = sphere.vertices * scale
        normals = clnormals.vertex_normals(vertices, sphere.faces, queue=queue)
        assert angles_deg(normals, expected).max() < 1e-3, scale
        assert clnormals.diagnose(vertices, sphere.faces).counts()["degenerate faces"] == 0


@pytest.mark.parametrize("scale", [1e-30, 1e30])
def test_every_function_at_extreme_scales(scale, queue):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    vertices, faces = sphere.vertices, sphere.faces
    faces_ok = clnormals.face_normals(vertices, faces, queue=queue)
    normals, areas = clnormals.face_normals(vertices * scale, faces, queue=queue, return_areas=True)
    assert angles_deg(normals, faces_ok).max() < 1e-3
    # areas come back in the caller's units (float32 holds 1e-60 as 0: the true value rounds to zero)
    _, unit_areas = clnormals.face_normals(vertices, faces, queue=queue, return_areas=True)
    with np.errstate(over="ignore"):  # 1e60 is inf in float32, as the function returns it
        expected_areas = (unit_areas.astype(np.float64) * scale**2).astype(np.float32)
    assert np.allclose(areas, expected_areas, rtol=1e-5, atol=0)
    corners = clnormals.corner_normals(vertices * scale, faces, queue=queue)
    assert angles_deg(corners.reshape(-1, 3), clnormals.corner_normals(vertices, faces).reshape(-1, 3)).max() < 1e-3
    soup = clnormals.soup_normals(vertices[faces] * scale, queue=queue)
    assert_unit_or_zero(soup.reshape(-1, 3))
    grid = np.stack(np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 15)), axis=-1)
    points = np.concatenate([grid, np.sin(3 * grid[..., :1])], axis=-1)
    assert (
        angles_deg(
            clnormals.grid_normals(points * scale, queue=queue).reshape(-1, 3),
            clnormals.grid_normals(points, queue=queue).reshape(-1, 3),
        ).max()
        < 1e-3
    )
    heights = np.sin(3 * grid[..., 0]) + 1e6  # far from zero too
    spacing = (1 / 19, 1 / 14)
    assert (
        angles_deg(
            clnormals.heightfield_normals(
                heights * scale, (spacing[0] * scale, spacing[1] * scale), queue=queue
            ).reshape(-1, 3),
            clnormals.heightfield_normals(heights - 1e6, spacing, queue=queue).reshape(-1, 3),
        ).max()
        < 1e-3
    )


def test_pipeline_frames_at_any_scale(queue):
    vertices, faces = procedural_mesh(1280, seed=5)
    topology = clnormals.Topology(faces, len(vertices))
    expected = clnormals.vertex_normals(vertices, topology, queue=queue)
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        for scale in (1e-35, 1e35):
            for frame in (vertices.astype(np.float64) * scale, (vertices * np.float32(scale)).astype(np.float32)):
                for copy in (True, False) if frame.dtype == np.float32 else (True,):
                    result = pipe.compute(frame, copy=copy)
                    assert angles_deg(result, expected).max() < 1e-3
        assert angles_deg(pipe.compute(vertices.astype(np.float64) + 1e12), expected).max() < 0.5


def test_masked_arrays_are_refused():
    vertices = np.ma.masked_array(np.eye(3), mask=[[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="vertices has 1 masked values"):
        clnormals.vertex_normals(vertices, [[0, 1, 2]])
    unmasked = np.ma.masked_array(np.eye(3))
    assert np.isfinite(clnormals.vertex_normals(unmasked, [[0, 1, 2]], backend="numpy")).all()


def test_device_frames_with_unsafe_rows_give_zero_rows_and_a_count(queue):
    import pyopencl.array as cl_array

    vertices, faces = procedural_mesh(1280, seed=6)
    topology = clnormals.Topology(faces, len(vertices))
    neighbours = np.unique(faces[(faces == 7).any(axis=1)])  # vertex 7 and its 1-ring
    for crease_angle in (None, 30.0):
        with clnormals.NormalsPipeline(topology, crease_angle=crease_angle, queue=queue) as pipe:
            good = pipe.submit(cl_array.to_device(queue, vertices))
            assert good.unsafe_rows == 0
            expected = good.result()
            for bad in (np.nan, np.inf, -1e30):
                frame = vertices.copy()
                frame[7] = (0.5, bad, 0.0)
                pending = pipe.submit(cl_array.to_device(queue, frame))
                result = pending.result()
                assert pending.unsafe_rows == 1
                assert np.isfinite(result).all(), "NaN left a kernel"
                assert_unit_or_zero(result.reshape(-1, 3))
                if crease_angle is None and not np.isfinite(bad):
                    assert np.all(result[neighbours] == 0)  # their sums were not finite
                    others = np.setdiff1d(np.arange(len(vertices)), neighbours)
                    assert np.array_equal(result[others], expected[others])
            # host frames are checked instead, and nothing is counted
            assert pipe.submit(vertices).unsafe_rows == 0
