"""Test helpers shared by the test modules: real meshes when ../shared/meshes
exists, procedural and random meshes, and the assertions of the accuracy
rule (docs/algorithms.md) against the numpy backend."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from clnormals.backends import numpy as specification
from clnormals.metrics import angles_deg, condition_numbers

MESH_DIR = Path(os.environ.get("CLNORMALS_MESH_DIR", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
REAL_MESHES = sorted(p.name for p in MESH_DIR.glob("*.obj")) if MESH_DIR.is_dir() else []


def load_real_mesh(name: str) -> trimesh.Trimesh:
    if not REAL_MESHES:
        pytest.skip(f"no real meshes: {MESH_DIR} does not exist (it is ../shared/meshes beside the checkout)")
    return trimesh.load(MESH_DIR / name, process=False, force="mesh")


def assert_unit_or_zero(normals: np.ndarray) -> None:
    assert normals.dtype == np.float32 and normals.flags.c_contiguous
    assert np.isfinite(normals).all(), "NaN or Inf in the output"
    lengths = np.linalg.norm(normals.astype(np.float64), axis=1)
    zero = lengths == 0
    assert np.all(np.abs(lengths[~zero] - 1) < 1e-5), f"non-unit rows: {np.abs(lengths[~zero] - 1).max()}"


def assert_directions_agree(actual, expected, max_deg: float) -> None:
    """Zero rows coincide exactly, and the other rows are within max_deg.
    (The angle to a zero vector is atan2(0, 0) = 0: comparing angles alone
    would let a wrongly zero row pass.)"""
    actual_zero = ~np.any(np.asarray(actual) != 0, axis=1)
    expected_zero = ~np.any(np.asarray(expected) != 0, axis=1)
    mismatch = np.flatnonzero(actual_zero != expected_zero)
    assert mismatch.size == 0, f"zero rows differ at {mismatch[:10].tolist()} ({mismatch.size} rows)"
    if (~actual_zero).any():
        error = angles_deg(np.asarray(actual)[~actual_zero], np.asarray(expected)[~actual_zero])
        assert error.max() <= max_deg, f"max error {error.max():.3g} deg > {max_deg}"


def assert_matches_reference(normals, vertices, faces, weighting, *, max_deg=0.01, p99_deg=1e-3, kappa_max=100.0):
    """the accuracy rule of docs/algorithms.md: within max_deg at every vertex whose sum is well
    conditioned (kappa <= kappa_max), p99 within p99_deg; zero exactly where
    the reference has no contributing face; unit-or-zero everywhere."""
    assert_unit_or_zero(normals)
    vertices64 = np.asarray(vertices, np.float32).astype(np.float64)
    expected = specification.vertex_normals(vertices64, faces, weighting)
    _, magnitudes = specification.vertex_normal_sums(vertices64, faces, weighting)
    kappa = condition_numbers(vertices64, faces, weighting)
    no_face = magnitudes == 0
    assert np.all(normals[no_face] == 0), "a vertex without contributing faces got a non-zero normal"
    good = kappa <= kappa_max
    lengths = np.linalg.norm(normals[good].astype(np.float64), axis=1)
    assert np.all(lengths > 0.5), "a well-conditioned vertex got a zero normal"
    if good.any():
        error = angles_deg(normals[good], expected[good])
        assert error.max() <= max_deg, f"max error {error.max():.3g} deg at {np.argmax(error)} ({weighting})"
        assert np.percentile(error, 99) <= p99_deg, f"p99 error {np.percentile(error, 99):.3g} deg ({weighting})"
    return expected


def procedural_mesh(n_faces: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A noisy sphere cut to exactly n_faces faces (vertices of the dropped
    faces stay, as isolated vertices)."""
    level = 0
    while 20 * 4**level < n_faces:
        level += 1
    sphere = trimesh.creation.icosphere(subdivisions=level)
    rng = np.random.default_rng(seed)
    vertices = sphere.vertices * (1 + 0.05 * rng.standard_normal((len(sphere.vertices), 1)))
    return vertices.astype(np.float32), sphere.faces[:n_faces].astype(np.int64)


@st.composite
def random_meshes(draw):
    """Random vertices on an exact lattice (degeneracies and slivers exact in
    float32) and faces with repeated indices, duplicated faces and isolated
    vertices."""
    n_vertices = draw(st.integers(1, 40))
    # coordinates on a lattice (small integers, or quarters up to 64) where
    # every float32 edge and cross product is exact, slivers included: the
    # comparison then isolates what kappa measures (summation, weights,
    # normalization).  Arbitrary floats would add edge rounding of
    # ~eps |p| / |edge|, which no float32 kernel avoids and kappa does not
    # see; slivers and scales are tested on their own below.
    if draw(st.booleans()):
        elements = st.integers(-4, 4).map(float)
    else:
        elements = st.integers(-256, 256).map(lambda q: q / 4.0)
    vertices = draw(hnp.arrays(np.float32, (n_vertices, 3), elements=elements))
    faces = draw(hnp.arrays(np.int64, (draw(st.integers(0, 80)), 3), elements=st.integers(0, n_vertices - 1)))
    if len(faces) and draw(st.booleans()):
        faces = np.concatenate([faces, faces[: len(faces) // 2]])  # duplicated faces
    return vertices, faces


MARGIN = 1e-4
"""Corners whose smooth/sharp decisions are this close to the threshold (in
n_f . n_g) may be decided either way by float32 rounding; the tight rule is
applied to the others, and their count is bounded."""


def assert_corners_match_reference(normals, vertices, faces, crease_angle, weighting, rule, *, max_ambiguous=0.01):
    """the accuracy rule of docs/algorithms.md applied per corner: within 0.01 deg (p99 1e-3 deg)
    where the sum is well conditioned (kappa <= 100) and no decision is
    within MARGIN of the threshold; zero exactly where no face contributes;
    unit-or-zero everywhere."""
    normals = np.asarray(normals)
    assert normals.shape == (len(faces), 3, 3)
    rows = normals.reshape(-1, 3)
    assert_unit_or_zero(rows)
    details = specification.corner_normal_details(
        np.asarray(vertices, np.float32).astype(np.float64), faces, crease_angle, weighting, rule
    )
    expected = details["normals"].reshape(-1, 3)
    kappa, margin = details["kappa"].ravel(), details["margin"].ravel()
    decided = margin > MARGIN
    assert (~decided).sum() <= max_ambiguous * decided.size, (
        f"{(~decided).sum()} of {decided.size} corners are ambiguous"
    )
    no_sum = (details["magnitude"].ravel() == 0) & decided
    assert np.all(rows[no_sum] == 0), "a corner without contributions got a non-zero normal"
    good = (kappa <= 100) & decided
    assert np.all(np.linalg.norm(rows[good], axis=1) > 0.5), "a well-conditioned corner got a zero normal"
    if good.any():
        error = angles_deg(rows[good], expected[good])
        where = np.flatnonzero(good)[np.argmax(error)]
        assert error.max() <= 0.01, f"max error {error.max():.3g} deg at corner {where} ({rule}, {weighting})"
        assert np.percentile(error, 99) <= 1e-3, f"p99 error {np.percentile(error, 99):.3g} deg"
    return expected.reshape(-1, 3, 3)
