"""Shared fixtures: an OpenCL queue (PoCL on CI), real meshes when
../shared/meshes exists, and output poisoning for every OpenCL test."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from clnormals.opencl import buffers

MESH_DIR = Path(os.environ.get("CLNORMALS_MESH_DIR", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
REAL_MESHES = sorted(p.name for p in MESH_DIR.glob("*.obj")) if MESH_DIR.is_dir() else []


@pytest.fixture(autouse=True)
def poison_outputs(monkeypatch):
    """Fill every output and scratch buffer with NaN before kernels write it."""
    monkeypatch.setattr(buffers, "POISON", True)


@pytest.fixture(scope="session")
def queue():
    from clnormals.opencl import default_queue

    return default_queue()


def load_real_mesh(name: str) -> trimesh.Trimesh:
    if not REAL_MESHES:
        pytest.skip(f"no real meshes: {MESH_DIR} does not exist (it is ../shared/meshes beside the checkout)")
    return trimesh.load(MESH_DIR / name, process=False, force="mesh")


from clnormals.reference import angles_deg  # noqa: E402 -- re-exported for the tests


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
    """DESIGN section 2: within max_deg at every vertex whose sum is well
    conditioned (kappa <= kappa_max), p99 within p99_deg; zero exactly where
    the reference has no contributing face; unit-or-zero everywhere."""
    from clnormals import reference

    assert_unit_or_zero(normals)
    vertices64 = np.asarray(vertices, np.float32).astype(np.float64)
    expected = reference.vertex_normals(vertices64, faces, weighting)
    _, magnitudes = reference.vertex_normal_sums(vertices64, faces, weighting)
    kappa = reference.condition_numbers(vertices64, faces, weighting)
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
