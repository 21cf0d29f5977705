"""Every bad input of the accuracy rule of docs/algorithms.md is refused with the right type and a
message that names the argument, the expectation and what was found."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import clnormals
from clnormals import validate

TRIANGLE_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
TRIANGLE_F = np.array([[0, 1, 2]])


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
@pytest.mark.parametrize(
    ("vertices", "error", "message"),
    [
        (np.zeros((3, 2)), ValueError, r"vertices must have shape \(V, 3\); found shape \(3, 2\)"),
        (np.zeros((3, 3, 1)), ValueError, r"found shape \(3, 3, 1\)"),
        (np.zeros(9), ValueError, r"found shape \(9,\)"),
        (np.zeros((3, 3), bool), TypeError, "vertices must hold real numbers; found dtype bool"),
        (np.zeros((3, 3), complex), TypeError, "found dtype complex128"),
        (np.array([["a", "b", "c"]] * 3), TypeError, "found dtype <U1"),
        (
            np.array([[0, 0, 0], [1, np.nan, 0], [0, 1, 0]]),
            ValueError,
            r"vertices must be finite; row 1 is \[1.0, nan, 0.0\]",
        ),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, np.inf]]), ValueError, "row 2"),
        # the caller's own value is quoted, not its float32 rounding
        (np.array([[0, 0, 0], [1e300, -np.inf, 0.1], [0, 1, 0]]), ValueError, r"row 1 is \[1e\+300, -inf, 0.1\]"),
    ],
)
def test_bad_vertices(vertices, error, message, backend):
    with pytest.raises(error, match=message):
        clnormals.vertex_normals(vertices, TRIANGLE_F, backend=backend)


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
@pytest.mark.parametrize(
    ("faces", "error", "message"),
    [
        (np.array([[0.0, 1.0, 2.0]]), TypeError, "faces must have an integer dtype; found dtype float64"),
        (np.array([[True, False, True]]), TypeError, "found dtype bool"),
        (np.array([[0, 1, 2, 0]]), ValueError, r"faces must have shape \(F, 3\); found shape \(1, 4\)"),
        (np.array([0, 1, 2]), ValueError, r"found shape \(3,\)"),
        (np.array([[0, 1, 2], [0, 1, 2], [0, -1, 2]]), ValueError, r"\[0, 3\); face 2 is \[0, -1, 2\]"),
        (np.array([[0, 1, 2], [3, 1, 2], [4, 1, 2]]), ValueError, r"face 1 is \[3, 1, 2\] \(found 2 such faces\)"),
    ],
)
def test_bad_faces(faces, error, message, backend):
    with pytest.raises(error, match=message):
        clnormals.vertex_normals(TRIANGLE_V, faces, backend=backend)


def test_bad_faces_in_topology_and_face_normals():
    with pytest.raises(ValueError, match="face 0 is"):
        clnormals.Topology([[0, 1, 5]], 3)
    with pytest.raises(TypeError, match="integer dtype"):
        clnormals.face_normals(TRIANGLE_V, TRIANGLE_F.astype(float))


def test_bad_options():
    with pytest.raises(
        ValueError, match=r"weighting must be one of \('uniform', 'area', 'angle', 'max'\); found 'areas'"
    ):
        clnormals.vertex_normals(TRIANGLE_V, TRIANGLE_F, weighting="areas")
    with pytest.raises(TypeError, match="weighting must be a str"):
        clnormals.vertex_normals(TRIANGLE_V, TRIANGLE_F, weighting=1)
    with pytest.raises(ValueError, match=r"backend must be one of \('opencl', 'numpy'\); found 'cuda'"):
        clnormals.vertex_normals(TRIANGLE_V, TRIANGLE_F, backend="cuda")
    with pytest.raises(ValueError, match="method must be one of"):
        clnormals.vertex_normals(TRIANGLE_V, TRIANGLE_F, method="atomic")
    with pytest.raises(ValueError, match="reorder must be one of"):
        clnormals.Topology(TRIANGLE_F, 3, reorder="morton")


def test_topology_size_mismatch():
    topology = clnormals.Topology(TRIANGLE_F, 4)
    with pytest.raises(ValueError, match="vertices has 3 rows but the topology was built for 4 vertices"):
        clnormals.vertex_normals(TRIANGLE_V, topology)


def test_mesh_argument_forms():
    mesh = trimesh.Trimesh(TRIANGLE_V, TRIANGLE_F, process=False)
    with pytest.raises(TypeError, match=r"either a trimesh\.Trimesh alone"):
        clnormals.vertex_normals(mesh, TRIANGLE_F)
    with pytest.raises(TypeError, match="faces_or_topology is required"):
        clnormals.vertex_normals(TRIANGLE_V)


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
def test_empty_meshes_are_valid(backend):
    assert clnormals.vertex_normals(np.zeros((0, 3)), np.zeros((0, 3), int), backend=backend).shape == (0, 3)
    assert clnormals.vertex_normals([], [], backend=backend).shape == (0, 3)
    lone = clnormals.vertex_normals(TRIANGLE_V, np.zeros((0, 3), np.int32), backend=backend)
    assert lone.dtype == np.float32 and np.all(lone == 0)
    assert clnormals.face_normals(TRIANGLE_V, [], backend=backend).shape == (0, 3)


def test_coercion_keeps_values():
    vertices = validate.vertices(np.arange(9, dtype=np.int16).reshape(3, 3).T)  # non-contiguous ints
    assert vertices.dtype == np.float32 and vertices.flags.c_contiguous
    assert vertices.tolist() == [[0, 3, 6], [1, 4, 7], [2, 5, 8]]
    faces = validate.faces(np.array([[0, 1, 2]], np.uint64), 3)
    assert faces.dtype == np.int32 and faces.tolist() == [[0, 1, 2]]


def test_vertex_count_limit():
    too_many = np.broadcast_to(np.zeros(3, np.float32), (2**31, 3))  # a view: no memory
    with pytest.raises(ValueError, match=r"vertices: at most 2147483647 vertices are supported; found 2147483648"):
        validate.vertices(too_many)
    with pytest.raises(ValueError, match=r"n_vertices must be in \[0, 2147483647\]; found 2147483648"):
        validate.faces([[0, 1, 2]], 2**31)
    with pytest.raises(ValueError, match="at most 715827882 faces"):
        validate.faces(np.broadcast_to(np.zeros(3, np.int32), (2**31 // 3 + 1, 3)), 3)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [0, 1, validate.SERIAL_DOT, validate.SERIAL_DOT + 1, 5 * validate.SERIAL_DOT + 7])
def test_sum_of_squares_matches_a_plain_sum(dtype, n):
    values = np.random.default_rng(n).normal(size=n).astype(dtype)
    expected = float(np.sum(values.astype(np.float64) ** 2))
    assert validate.sum_of_squares(values) == pytest.approx(expected, rel=1e-5 if dtype == np.float32 else 1e-12)


def test_sum_of_squares_overflows_to_inf_and_keeps_nan():
    big = np.full(3 * validate.SERIAL_DOT, 1e30, np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        assert validate.sum_of_squares(big) == np.inf
        big[-1] = np.nan
        assert np.isnan(validate.sum_of_squares(big))


def test_no_long_dot_in_the_checks(monkeypatch):
    """numpy's OpenBLAS threads a long float64 dot, and its spinning workers
    then slow the OpenCL device's threads: the checks keep every dot short."""
    lengths = []
    dot = np.dot

    def counting_dot(a, b, *args, **kwargs):
        lengths.append(np.size(a))
        return dot(a, b, *args, **kwargs)

    monkeypatch.setattr(np, "dot", counting_dot)
    rng = np.random.default_rng(1)
    for vertices in (rng.normal(size=(50_000, 3)), rng.normal(size=(50_000, 3)).astype(np.float32) * 1e30):
        validate.positions(vertices)
    assert lengths and max(lengths) <= validate.SERIAL_DOT


@pytest.mark.parametrize("offset", [0.0, 1e3, 6.4e9])
@pytest.mark.parametrize("scale", [1e-30, 1.0, 1e20])
def test_float64_positions_take_the_safe_frame_bits(offset, scale):
    """The one-pass route for float64 input gives what the safe frame gives:
    centred in float64, scaled by a power of two only when needed, rounded."""
    vertices = np.random.default_rng(2).normal(size=(30_000, 3)) * scale + offset
    out = np.empty(vertices.shape, np.float32)
    for result, exponent in (validate.positions(vertices), validate.positions(vertices, out=out)):
        data, _, expected_exponent = validate.safe_frame(vertices, "vertices", None, columns=3)
        assert exponent == expected_exponent
        np.testing.assert_array_equal(result, data.astype(np.float32))
