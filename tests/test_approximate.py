"""Normals without adjacency: sphere and implicit approximations, concavity
signs, normal transforms, approximation error; analytic truths, the float64
reference, real meshes when present, bad input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

import clnormals
from clnormals import implicit, metrics

from . import oracles
from .helpers import REAL_MESHES, angles_deg, assert_unit_or_zero, load_real_mesh


def icosphere(level: int, radius: float = 1.0, center=(0.0, 0.0, 0.0)):
    sphere = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return (sphere.vertices + center).astype(np.float32), sphere.faces


def torus(major: float = 2.0, minor: float = 0.7):
    mesh = trimesh.creation.torus(major, minor, major_sections=48, minor_sections=24)
    return mesh.vertices.astype(np.float32), mesh.faces


def dented_sphere():
    """An icosphere with a deep, narrow well pushed straight down into its
    north side, past the center's height: watertight, embedded, and not
    star-shaped around the center, so some vertices face it."""
    vertices, faces = icosphere(4)
    p = vertices.astype(np.float64)
    r2 = p[:, 0] ** 2 + p[:, 1] ** 2
    well = np.where(p[:, 2] > 0, np.clip(1 - r2 / 0.25, 0, 1) ** 2, 0.0)
    p[:, 2] -= 1.2 * well
    return p.astype(np.float32), faces


def assert_signs_are_right(signs, vertices, faces, center):
    """The signs against an independent inside test: a point a small step
    from each vertex towards the center is inside the solid (winding number
    ~1) exactly where the sign is +1."""
    p = vertices.astype(np.float64)
    towards = center - p
    length = np.linalg.norm(towards, axis=1, keepdims=True)
    step = 1e-4 * np.linalg.norm(np.ptp(p, axis=0))
    probe = p + step * np.divide(towards, length, out=np.zeros_like(towards), where=length > 0)
    inside = oracles.winding_numbers(probe, vertices, faces) > 0.5
    wrong = np.flatnonzero((signs == 1) != inside)
    assert wrong.size == 0, f"{wrong.size} signs disagree with the winding number, e.g. vertices {wrong[:5]}"


def assert_signs_point_outward(signs, vertices, faces, center, cos_min=0.2, fraction=1.0):
    """sign * (p - c) . n_mesh > 0 wherever the mesh normal is not nearly
    perpendicular to p - c, at (at least) ``fraction`` of those vertices."""
    normals = clnormals.vertex_normals(vertices, faces).astype(np.float64)
    radial = vertices.astype(np.float64) - center
    cos = np.einsum("ij,ij->i", radial, normals) / np.linalg.norm(radial, axis=1)
    clear = np.abs(cos) > cos_min
    assert clear.mean() > 0.5
    agree = np.mean(signs[clear] * cos[clear] > 0)
    assert agree >= fraction, f"{np.sum(signs[clear] * cos[clear] <= 0)} vertices disagree ({agree:.4f})"
    return agree


# -- sphere normals, fit_sphere ----------------------------------------------------------


def test_sphere_normals_converge_to_the_mesh_normals(queue):
    errors = []
    for level in (2, 3, 4, 5):
        vertices, faces = icosphere(level, radius=2.0, center=(1.0, -2.0, 0.5))
        approx = clnormals.sphere_normals(vertices, queue=queue)
        assert_unit_or_zero(approx)
        assert np.allclose(approx, clnormals.sphere_normals(vertices, backend="numpy"), atol=1e-6)
        errors.append(clnormals.approximation_error(vertices, faces, approx)["max"])
        # Max's weighting is exact on a sphere: only float32 rounding is left
        assert clnormals.approximation_error(vertices, faces, approx, weighting="max")["max"] < 1e-3
    # area weighting: the worst (irregular) vertices converge at first order
    assert all(a / b > 1.8 for a, b in itertools.pairwise(errors)), errors


def test_sphere_normals_with_a_center_and_signs(queue):
    vertices, _ = icosphere(2)
    center = np.array([0.1, 0.2, -0.3])
    signs = np.where(np.arange(len(vertices)) % 3 == 0, -1, 1)
    got = clnormals.sphere_normals(vertices, center, signs, queue=queue)
    expected = signs[:, None] * (vertices - center) / np.linalg.norm(vertices - center, axis=1)[:, None]
    assert angles_deg(got, expected).max() < 1e-4
    # a vertex at the center: defined (zero), no NaN
    at_center = np.vstack([vertices, center.astype(np.float32)])
    result = clnormals.sphere_normals(at_center, center, queue=queue)
    assert np.isfinite(result).all() and not result[-1].any()


def test_fit_sphere_recovers_a_sphere():
    vertices, _ = icosphere(3, radius=2.5, center=(3.0, -1.0, 7.0))
    noise = np.random.default_rng(0).standard_normal(vertices.shape) * 1e-4
    center, radius = clnormals.fit_sphere(vertices + noise)
    assert np.allclose(center, [3.0, -1.0, 7.0], atol=1e-3) and abs(radius - 2.5) < 1e-3
    with pytest.raises(ValueError, match="not all lie on one plane"):
        clnormals.fit_sphere(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]], np.float32))


# -- concavity signs -------------------------------------------------------------------------


def test_concavity_signs_of_a_torus(queue):
    vertices, faces = torus()
    signs = clnormals.concavity_signs(vertices, faces, np.zeros(3), queue=queue)
    assert signs.dtype == np.int8 and set(np.unique(signs)) <= {-1, 1}
    assert np.array_equal(signs, clnormals.concavity_signs(vertices, faces, np.zeros(3), backend="numpy"))
    radius = np.linalg.norm(vertices[:, :2].astype(np.float64), axis=1)
    assert np.all(signs[radius < 2.0 - 1e-4] == -1)  # the inner ring faces the center in the hole
    assert np.all(signs[radius > 2.0 + 1e-4] == 1)
    assert_signs_are_right(signs, vertices, faces, np.zeros(3))
    assert_signs_point_outward(signs, vertices, faces, np.zeros(3))


@pytest.mark.slow
def test_concavity_signs_of_a_dented_sphere(queue):
    vertices, faces = dented_sphere()
    assert trimesh.Trimesh(vertices, faces, process=False).is_watertight
    # the origin lies in the well (outside the solid); the second center inside it
    for center in (np.zeros(3), np.array([0.6, 0.0, -0.3])):
        signs = clnormals.concavity_signs(vertices, faces, center, queue=queue)
        assert np.array_equal(signs, clnormals.concavity_signs(vertices, faces, center, backend="numpy"))
        assert (signs == -1).any() and (signs == 1).any()  # the well's walls face the center
        assert_signs_are_right(signs, vertices, faces, center)
        # at the well's sharp rim the averaged vertex normal misleads the dot
        # check at a few vertices (8 of 2562 here), whose signs the winding
        # number above confirms
        assert_signs_point_outward(signs, vertices, faces, center, fraction=0.99)


@pytest.mark.slow
@pytest.mark.skipif(not REAL_MESHES, reason="no ../shared/meshes")
def test_concavity_signs_of_spot(queue):
    mesh = load_real_mesh("spot.obj")
    # the file splits vertices along its texture seams: weld them, so that the
    # mesh normals (for the dot check) see the faces on both sides
    vertices, index = clnormals.weld(mesh.vertices)
    faces = index[mesh.faces]
    signs = clnormals.concavity_signs(vertices, faces, queue=queue)
    center = vertices.astype(np.float64).mean(axis=0)
    assert np.array_equal(signs, clnormals.concavity_signs(vertices, faces, backend="numpy"))
    assert (signs == -1).sum() > 100
    assert_signs_are_right(signs, vertices, faces, center)
    # the vertex normal, an average, can disagree with the surface crossed
    # towards the center at a few sharp vertices (horn tips, ear rims), where
    # the winding number above confirms the sign: 13 of 2930 here
    assert_signs_point_outward(signs, vertices, faces, center, fraction=0.99)
    # the texture-split file gives the same signs at the same positions (same
    # center: its default, the centroid, counts the split vertices twice)
    split = clnormals.concavity_signs(mesh.vertices, mesh.faces, center, queue=queue)
    assert np.array_equal(split, signs[index])


def test_concavity_ties_are_exact_and_deterministic(queue):
    # an axis-aligned cube with the center at its middle: every segment from
    # a vertex runs along a diagonal through other vertices' planes and edges
    cube = trimesh.creation.box(extents=(2, 2, 2))
    cube = trimesh.remesh.subdivide(*trimesh.remesh.subdivide(cube.vertices, cube.faces))
    vertices, faces = np.asarray(cube[0], np.float32), np.asarray(cube[1])
    signs = clnormals.concavity_signs(vertices, faces, np.zeros(3), queue=queue)
    assert np.all(signs == 1)  # convex, center inside
    assert np.array_equal(signs, clnormals.concavity_signs(vertices, faces, np.zeros(3), backend="numpy"))
    # the center on a face, and outside: still defined, and equal between backends
    for center in (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 3.0])):
        got = clnormals.concavity_signs(vertices, faces, center, queue=queue)
        assert np.array_equal(got, clnormals.concavity_signs(vertices, faces, center, backend="numpy"))
    outside = clnormals.concavity_signs(vertices, faces, np.array([0.0, 0.0, 3.0]), queue=queue)
    assert_signs_point_outward(outside, vertices, faces, np.array([0.0, 0.0, 3.0]))


# -- implicit surfaces ----------------------------------------------------------------------


def near_surface_points(name: str) -> np.ndarray:
    rng = np.random.default_rng(1)
    if name == "torus":
        vertices, _ = torus(3.0, 1.0)
    else:
        vertices, _ = icosphere(3)
        vertices = vertices * np.float32(2.0) + np.float32(0.3)
    return (vertices + 0.01 * rng.standard_normal(vertices.shape)).astype(np.float32)


BUILTIN_PARAMS = {
    "sphere": {"center": (0.3, 0.3, 0.3), "radius": 2.0},
    "ellipsoid": {"center": (0.3, 0.3, 0.3), "radii": (1.0, 2.0, 3.0)},
    "plane": {"point": (0.0, 1.0, 0.0), "normal": (1.0, 2.0, -0.5)},
    "cylinder": {"point": (0.3, 0.3, 0.3), "axis": (0.0, 1.0, 1.0), "radius": 2.0},
    "torus": {"major": 3.0, "minor": 1.0},
}


@pytest.mark.parametrize("name", sorted(implicit.BUILTINS))
def test_builtins_agree_with_their_analytic_gradients(name, queue):
    _, _, params = implicit.resolve(name, None, BUILTIN_PARAMS[name])
    # a mesh close to the surface: points on it, jittered by 1% of its size
    points = oracles.implicit_surface_points(name, params, noise=0.01, seed=2).astype(np.float32)
    normals = clnormals.implicit_normals(points, name, params=BUILTIN_PARAMS[name], queue=queue)
    assert_unit_or_zero(normals)
    expected = oracles.implicit_gradients(name, points, params)
    assert angles_deg(normals, expected).max() <= 0.01
    # with no noise the gradient is the surface's own normal
    on_surface = oracles.implicit_surface_points(name, params, seed=3).astype(np.float32)
    exact = oracles.implicit_gradients(name, on_surface, params)
    assert angles_deg(clnormals.implicit_normals(on_surface, name, params=BUILTIN_PARAMS[name]), exact).max() <= 0.01


def test_user_expressions_gradients_and_parameters(queue):
    points = near_surface_points("sphere")
    expected = oracles.implicit_gradients("sphere", points, {"center": np.zeros(3)})
    by_differences = clnormals.implicit_normals(points, "dot(p, p) - 4.0f", queue=queue)
    by_gradient = clnormals.implicit_normals(points, "dot(p, p) - 4.0f", grad="2.0f * p", queue=queue)
    assert angles_deg(by_differences, expected).max() <= 0.01
    assert angles_deg(by_gradient, expected).max() <= 1e-4
    shifted = clnormals.implicit_normals(
        points, "dot(p - c, p - c) - r * r", params={"c": (1.0, 0.0, 0.0), "r": 2.0}, queue=queue
    )
    expected_shifted = oracles.implicit_gradients("sphere", points, {"center": np.array([1.0, 0.0, 0.0])})
    assert angles_deg(shifted, expected_shifted).max() <= 0.01
    # an expression undefined at some vertices gives zeros there, not NaN
    undefined = clnormals.implicit_normals(points, "sqrt(p.x) - 1.0f", queue=queue)
    assert np.isfinite(undefined).all() and not undefined[points[:, 0] < -0.1].any()


def test_a_bad_expression_reports_the_expression_and_the_log(queue):
    points = near_surface_points("sphere")
    with pytest.raises(clnormals.ImplicitExpressionError, match=r"dot\(p, q\)") as caught:
        clnormals.implicit_normals(points, "dot(p, q) - 1.0f", queue=queue)
    assert "q" in str(caught.value) and "error" in str(caught.value).lower()
    with pytest.raises(clnormals.ImplicitExpressionError, match="grad"):
        clnormals.implicit_normals(points, "dot(p, p) - 1.0f", grad="2.0f * q", queue=queue)
    with pytest.raises(ValueError, match="C identifier"):
        clnormals.implicit_normals(points, "p.x", params={"2x": 1.0})
    with pytest.raises(ValueError, match="unknown parameters"):
        clnormals.implicit_normals(points, "sphere", params={"radiuss": 1.0})
    with pytest.raises(ValueError, match="finite number or 3-vector"):
        clnormals.implicit_normals(points, "p.x - r", params={"r": (1.0, 2.0)})
    with pytest.raises(TypeError, match="non-empty OpenCL C expression"):
        clnormals.implicit_normals(points, "")
    with pytest.raises(ValueError, match="zero vector"):
        clnormals.implicit_normals(points, "plane", params={"normal": (0, 0, 0)})


def test_expressions_are_built_once(queue):
    from clnormals.backends.opencl import programs

    points = near_surface_points("sphere")
    clnormals.implicit_normals(points, "dot(p, p) - 2.0f", queue=queue)
    built = programs.program_count()
    for radius in (1.0, 2.0, 3.0):  # parameters are arguments, not sources
        clnormals.implicit_normals(points, "dot(p, p) - r", params={"r": radius}, queue=queue)
    assert programs.program_count() == built + 1


# -- transforms -----------------------------------------------------------------------------------


def random_affine(rng, reflect: bool) -> np.ndarray:
    matrix = np.eye(4)
    linear = rng.standard_normal((3, 3)) + 2 * np.eye(3)
    if (np.linalg.det(linear) < 0) != reflect:
        linear[0] *= -1
    matrix[:3, :3] = linear
    matrix[:3, 3] = rng.standard_normal(3)
    return matrix


def transformed(vertices: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    return (vertices.astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]).astype(np.float32)


def well_conditioned(vertices, faces, weighting) -> np.ndarray:
    return metrics.condition_numbers(vertices.astype(np.float64), faces, weighting) <= 100


@pytest.mark.parametrize("reflect", [False, True])
def test_transformed_area_normals_equal_the_transformed_mesh(reflect, queue):
    rng = np.random.default_rng(7 + reflect)
    vertices, faces = icosphere(3)
    vertices = (vertices * (1 + 0.2 * rng.standard_normal((len(vertices), 1)))).astype(np.float32)
    normals = clnormals.vertex_normals(vertices, faces, queue=queue)
    for _ in range(5):
        matrix = random_affine(rng, reflect)
        moved = transformed(vertices, matrix)
        expected = clnormals.vertex_normals(moved, faces, queue=queue)
        got = clnormals.transform_normals(normals, matrix, queue=queue)
        good = well_conditioned(moved, faces, "area")
        assert angles_deg(got[good], expected[good]).max() <= 0.01
        assert angles_deg(got, clnormals.transform_normals(normals, matrix, backend="numpy")).max() < 1e-4


@pytest.mark.parametrize("weighting", clnormals.WEIGHTINGS)
def test_rigid_maps_preserve_every_weighting(weighting, queue):
    rng = np.random.default_rng(11)
    vertices, faces = icosphere(3)
    vertices = (vertices * (1 + 0.2 * rng.standard_normal((len(vertices), 1)))).astype(np.float32)
    normals = clnormals.vertex_normals(vertices, faces, weighting=weighting, queue=queue)
    rotation, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    for linear in (rotation, 3.0 * rotation, np.diag([-1.0, 1.0, 1.0]) @ rotation):
        moved = (vertices.astype(np.float64) @ linear.T).astype(np.float32)
        expected = clnormals.vertex_normals(moved, faces, weighting=weighting, queue=queue)
        got = clnormals.transform_normals(normals, linear, queue=queue)
        good = well_conditioned(moved, faces, weighting)
        assert angles_deg(got[good], expected[good]).max() <= 0.01


def test_batched_transforms_and_degenerate_matrices(queue):
    rng = np.random.default_rng(3)
    normals = rng.standard_normal((50, 3)).astype(np.float32)
    matrices = np.stack([random_affine(rng, bool(k % 2)) for k in range(4)])
    batch = clnormals.transform_normals(normals, matrices, queue=queue)
    assert batch.shape == (4, 50, 3)
    for k in range(4):
        assert np.array_equal(batch[k], clnormals.transform_normals(normals, matrices[k], queue=queue))
    per_instance = clnormals.transform_normals(np.stack([normals] * 4), matrices, queue=queue)
    assert np.array_equal(per_instance, batch)
    assert clnormals.transform_normals(np.stack([normals] * 2), matrices[0], queue=queue).shape == (2, 50, 3)
    singular = np.diag([1.0, 1.0, 0.0])  # a projection: normals map to +-z or to zero
    flat = clnormals.transform_normals(normals, singular, queue=queue)
    assert np.isfinite(flat).all()
    assert np.allclose(np.abs(flat[np.any(flat != 0, axis=1)]), [0, 0, 1])
    huge = clnormals.transform_normals(normals, 1e30 * np.eye(3), queue=queue)  # scaled inside: no overflow
    assert angles_deg(huge, normals).max() < 1e-4


# -- approximation error, bad input -----------------------------------------------------------


def test_approximation_error_reports_statistics(queue):
    vertices, faces = icosphere(3)
    report = clnormals.approximation_error(vertices, faces, clnormals.sphere_normals(vertices), queue=queue)
    assert set(report) >= {"mean", "p50", "p95", "max", "histogram", "bin_edges", "compared", "skipped"}
    assert report["max"] < 1.0 and report["histogram"].sum() == report["compared"] == len(vertices)
    dented, faces = dented_sphere()
    worse = clnormals.approximation_error(dented, faces, clnormals.sphere_normals(dented), queue=queue)
    signed = clnormals.sphere_normals(dented, signs=clnormals.concavity_signs(dented, faces))
    better = clnormals.approximation_error(dented, faces, signed, queue=queue)
    assert worse["max"] > 90 and better["max"] < worse["max"] and better["mean"] < worse["mean"]


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda: clnormals.sphere_normals(np.zeros((3, 2))), ValueError, r"shape \(V, 3\)"),
        (lambda: clnormals.sphere_normals(np.zeros((3, 3)), center=(0, 0)), ValueError, "center must be"),
        (lambda: clnormals.sphere_normals(np.zeros((3, 3)), signs=[1, 0, 1]), ValueError, r"\+1 or -1"),
        (lambda: clnormals.sphere_normals(np.zeros((3, 3)), signs=[1, 1]), ValueError, r"shape \(3,\)"),
        (lambda: clnormals.concavity_signs(np.zeros((3, 3)), [[0, 1, 5]]), ValueError, "faces must index"),
        (lambda: clnormals.transform_normals(np.zeros((3, 3)), np.eye(2)), ValueError, "matrix must have shape"),
        (lambda: clnormals.transform_normals(np.zeros((3, 3)), np.full((3, 3), np.nan)), ValueError, "finite"),
        (lambda: clnormals.transform_normals(np.zeros((2, 3, 3)), np.stack([np.eye(3)] * 3)), ValueError, "instances"),
        (lambda: clnormals.transform_normals(np.zeros(3), np.eye(3)), ValueError, "normals must have shape"),
        (lambda: clnormals.approximation_error(np.zeros((3, 3)), [[0, 1, 2]], np.zeros((2, 3))), ValueError, "approx"),
        (lambda: clnormals.implicit_normals(np.zeros((3, 3)), "p.x", step=-1.0), ValueError, "step must be"),
    ],
)
def test_bad_input_is_refused(call, error, message):
    with pytest.raises(error, match=message):
        call()
