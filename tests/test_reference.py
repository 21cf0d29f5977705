"""The float64 reference against analytic truths and against the literal
O(V F) translation of the seed's algorithm."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from clnormals import metrics, validate
from clnormals.backends import numpy as specification

from . import oracles
from .helpers import angles_deg, procedural_mesh


def test_icosphere_normals_converge_to_unit_positions():
    # the icosphere is centred at zero: the true normal is the unit position;
    # Max's weights are exact on a sphere, the others converge as it refines
    for weighting in validate.WEIGHTINGS:
        errors = []
        for level in (2, 3, 4):
            sphere = trimesh.creation.icosphere(subdivisions=level)
            normals = specification.vertex_normals(sphere.vertices, sphere.faces, weighting)
            truth = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
            errors.append(angles_deg(normals, truth).max())
        if weighting == "max":
            assert max(errors) < 1e-9
        else:
            assert errors[0] > 1.5 * errors[1] > 2.25 * errors[2], errors


def test_cube_corner_normals_are_diagonals_with_angle_weighting():
    # each square side meets a corner at 90 degrees however it is split into
    # triangles, so angle weighting gives the exact diagonal; area weighting
    # does not (a corner can touch one triangle of a side or two)
    box = trimesh.creation.box()
    normals = specification.vertex_normals(box.vertices, box.faces, "angle")
    assert np.allclose(normals, np.sign(box.vertices) / np.sqrt(3), atol=1e-12)


def test_flipped_triangle():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    up = specification.vertex_normals(vertices, [[0, 1, 2]])
    down = specification.vertex_normals(vertices, [[0, 2, 1]])
    assert np.array_equal(up, np.tile([0, 0, 1.0], (3, 1)))
    assert np.array_equal(down, np.tile([0, 0, -1.0], (3, 1)))


def test_degenerate_faces_contribute_nothing():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [5, 5, 5]], float)
    faces = [[0, 1, 2], [0, 1, 3], [1, 1, 2]]  # collinear, repeated index
    for weighting in validate.WEIGHTINGS:
        normals = specification.vertex_normals(vertices, faces, weighting)
        assert np.array_equal(normals[:3], np.tile([0, 0, 1.0], (3, 1)))
        assert np.array_equal(normals[3:], np.zeros((2, 3)))  # only in a zero-area face; isolated


@pytest.mark.parametrize("weighting", validate.WEIGHTINGS)
@pytest.mark.parametrize("seed", range(3))
def test_seed_oracle_equals_vectorized_reference(weighting, seed):
    vertices, faces = procedural_mesh(60, seed)
    faces = faces.copy()
    faces[::7, 1] = faces[::7, 0]  # some repeated-index faces
    expected = oracles.seed_vertex_normals(vertices, faces, weighting)
    actual = specification.vertex_normals(vertices, faces, weighting)
    assert np.allclose(actual, expected, atol=1e-12)


def test_condition_numbers():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    kappa = metrics.condition_numbers(vertices, [[0, 1, 2], [0, 2, 1]])  # two opposite faces cancel
    assert np.all(np.isinf(kappa[:3])) and np.isinf(kappa[3])
    kappa = metrics.condition_numbers(vertices, [[0, 1, 2]])
    assert np.allclose(kappa[:3], 1) and np.isinf(kappa[3])
