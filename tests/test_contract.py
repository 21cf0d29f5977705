"""The backend contract: every public operation runs on both backends over
the same inputs and gives the same shapes, dtypes and errors, and results
that agree by the accuracy rule of docs/algorithms.md; the backends
themselves take exactly the same arguments (clnormals.backends)."""

from __future__ import annotations

import inspect
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import clnormals
from clnormals import backends
from clnormals.backends import numpy as specification
from clnormals.metrics import angles_deg

from .helpers import procedural_mesh

VERTICES, FACES = procedural_mesh(1200, seed=21)
TOPOLOGY = clnormals.Topology(FACES, len(VERTICES))
GRID_POINTS = np.stack(np.meshgrid(np.linspace(0, 2, 17), np.linspace(0, 1, 9)), axis=-1)
GRID_POINTS = np.concatenate([GRID_POINTS, 0.2 * np.sin(3 * GRID_POINTS[..., :1])], axis=-1).astype(np.float32)
HEIGHTS = (0.3 * np.cos(np.arange(9)[:, None] * 0.7) * np.sin(np.arange(13) * 0.4)).astype(np.float32)
SPHERE_NORMALS = clnormals.sphere_normals(VERTICES, backend="numpy")
MATRIX = np.array([[2.0, 0.3, 0.0], [0.0, 0.5, 0.1], [0.2, 0.0, -1.5]])
FRAMES = np.stack([VERTICES * (1 + 0.1 * t) for t in range(3)])
SOUP = VERTICES[FACES[:200]]

# name -> call(backend, out) of one public operation; each returns an array
# (or normals and areas) in its documented shape and dtype, written into
# ``out`` when one is given
OPERATIONS = {
    "face_normals": lambda b, out=None: clnormals.face_normals(VERTICES, FACES, backend=b, return_areas=True, out=out),
    **{
        f"vertex_normals[{w}]": lambda b, out=None, w=w: clnormals.vertex_normals(
            VERTICES, FACES, weighting=w, backend=b, out=out
        )
        for w in clnormals.WEIGHTINGS
    },
    "vertex_normals[topology]": lambda b, out=None: clnormals.vertex_normals(VERTICES, TOPOLOGY, backend=b, out=out),
    **{
        f"corner_normals[{rule}]": lambda b, out=None, rule=rule: clnormals.corner_normals(
            VERTICES, FACES, crease_angle=20.0, rule=rule, weighting="angle", backend=b, out=out
        )
        for rule in clnormals.RULES
    },
    "soup_normals": lambda b, out=None: clnormals.soup_normals(SOUP, backend=b, out=out),
    "soup_normals[crease]": lambda b, out=None: clnormals.soup_normals(SOUP, crease_angle=25.0, backend=b, out=out),
    "grid_normals": lambda b, out=None: clnormals.grid_normals(GRID_POINTS, wrap=(False, True), backend=b, out=out),
    "heightfield_normals": lambda b, out=None: clnormals.heightfield_normals(
        HEIGHTS, (0.5, 0.7), diagonal="anti", backend=b, out=out
    ),
    "sphere_normals": lambda b, out=None: clnormals.sphere_normals(VERTICES, center=(0.1, 0, 0), backend=b, out=out),
    "concavity_signs": lambda b, out=None: clnormals.concavity_signs(VERTICES, FACES, backend=b, out=out),
    "transform_normals": lambda b, out=None: clnormals.transform_normals(SPHERE_NORMALS, MATRIX, backend=b, out=out),
    "implicit_normals": lambda b, out=None: clnormals.implicit_normals(
        VERTICES, "torus", params={"major": 0.7, "minor": 0.2}, backend=b, out=out
    ),
    "vertex_normals_batch": lambda b, out=None: clnormals.vertex_normals_batch(FRAMES, TOPOLOGY, backend=b, out=out),
    "corner_normals_batch": lambda b, out=None: clnormals.corner_normals_batch(FRAMES, TOPOLOGY, backend=b, out=out),
    "NormalsPipeline.map": lambda b, out=None: _pipeline(b, out),
}


def _pipeline(backend, out):
    with clnormals.NormalsPipeline(TOPOLOGY, weighting="max", backend=backend) as pipe:
        if out is None:
            return np.stack(list(pipe.map(FRAMES)))
        for frame, row in zip(FRAMES, out, strict=True):
            pipe.compute(frame, out=row)
        return out


def _arrays(result) -> list[np.ndarray]:
    return list(result) if isinstance(result, tuple) else [result]


def _assert_rows_agree(actual: np.ndarray, expected: np.ndarray) -> None:
    """The accuracy rule on inputs whose sums are well conditioned (noisy
    spheres, smooth grids): zero rows coincide, the others within 0.01 deg,
    p99 within 1e-3 deg."""
    actual, expected = actual.reshape(-1, 3), expected.reshape(-1, 3)
    actual_zero, expected_zero = ~actual.any(axis=1), ~expected.any(axis=1)
    assert np.array_equal(actual_zero, expected_zero), "zero rows differ"
    error = angles_deg(actual[~actual_zero], expected[~actual_zero])
    assert error.max() <= 0.01 and np.percentile(error, 99) <= 1e-3, f"max {error.max():.3g} deg"


@pytest.mark.parametrize("name", sorted(OPERATIONS))
def test_both_backends_agree_in_shape_dtype_and_value(name, queue):
    on_opencl = _arrays(OPERATIONS[name]("opencl"))
    on_numpy = _arrays(OPERATIONS[name]("numpy"))
    assert len(on_opencl) == len(on_numpy)
    for actual, expected in zip(on_opencl, on_numpy, strict=True):
        assert actual.shape == expected.shape and actual.dtype == expected.dtype
        assert actual.flags.c_contiguous and expected.flags.c_contiguous
        assert np.isfinite(actual).all() and np.isfinite(expected).all()
        if actual.dtype == np.int8:  # signs: decided exactly on the same integer grid
            assert np.array_equal(actual, expected)
        elif actual.shape[-1] == 3:
            _assert_rows_agree(actual, expected)
        else:  # areas
            assert np.allclose(actual, expected, rtol=1e-5, atol=0)


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
@pytest.mark.parametrize("name", sorted(OPERATIONS))
def test_out_is_written_and_returned(name, backend, queue):
    """Every operation that returns an array takes ``out=`` (face_normals'
    is for the normals; areas_out for the areas)."""
    expected = _arrays(OPERATIONS[name](backend))[0]
    out = np.full(expected.shape, -7, expected.dtype)
    assert _arrays(OPERATIONS[name](backend, out))[0] is out
    assert np.array_equal(out, expected)
    areas = np.full(len(FACES), -7, np.float32)
    _, got_areas = clnormals.face_normals(VERTICES, FACES, backend=backend, return_areas=True, areas_out=areas)
    assert got_areas is areas and np.array_equal(areas, OPERATIONS["face_normals"](backend)[1])


def _overlapping(first_shape, second_shape, shift):
    """Two float32 C-contiguous zero arrays over one buffer, the second
    starting ``shift`` floats before the first ends (0: just after it)."""
    first_size, second_size = int(np.prod(first_shape)), int(np.prod(second_shape))
    buffer = np.zeros(first_size + second_size, np.float32)
    first = buffer[:first_size].reshape(first_shape)
    return first, buffer[first_size - shift : first_size - shift + second_size].reshape(second_shape)


def _vertex_normals_into_own_positions(backend):
    positions = VERTICES.copy()
    return clnormals.vertex_normals(positions, FACES, backend=backend, out=positions)


def _corner_normals_into_overlap(backend):
    positions, out = _overlapping(VERTICES.shape, (len(FACES), 3, 3), shift=3)
    positions[...] = VERTICES
    return clnormals.corner_normals(positions, FACES, backend=backend, out=out)


def _areas_into_the_normals(backend):
    normals, areas = _overlapping((len(FACES), 3), (len(FACES),), shift=1)
    return clnormals.face_normals(VERTICES, FACES, backend=backend, out=normals, areas_out=areas)


def _grid_normals_into_own_points(backend):
    points = GRID_POINTS.copy()
    return clnormals.grid_normals(points, backend=backend, out=points)


def _in_place(call, array):
    """``call(copy, out=copy)`` on a copy of ``array``."""
    copy = array.copy()
    return call(copy, out=copy)


BAD_CALLS = {
    "out is vertices": _vertex_normals_into_own_positions,
    "sphere out is vertices": lambda b: _in_place(
        lambda v, out: clnormals.sphere_normals(v, backend=b, out=out), VERTICES
    ),
    "transform out is normals": lambda b: _in_place(
        lambda n, out: clnormals.transform_normals(n, MATRIX, backend=b, out=out), SPHERE_NORMALS
    ),
    "out overlaps vertices": _corner_normals_into_overlap,
    "areas_out overlaps out": _areas_into_the_normals,
    "grid out is its points": _grid_normals_into_own_points,
    "weighting": lambda b: clnormals.vertex_normals(VERTICES, FACES, weighting="mean", backend=b),
    "weighting type": lambda b: clnormals.corner_normals(VERTICES, FACES, weighting=2, backend=b),
    "rule": lambda b: clnormals.corner_normals(VERTICES, FACES, rule="wedge", backend=b),
    "crease_angle": lambda b: clnormals.corner_normals(VERTICES, FACES, crease_angle=181, backend=b),
    "NaN": lambda b: clnormals.vertex_normals(np.full((3, 3), np.nan), [[0, 1, 2]], backend=b),
    "face index": lambda b: clnormals.face_normals(VERTICES, [[0, 1, len(VERTICES)]], backend=b),
    "out shape": lambda b: clnormals.vertex_normals(VERTICES, FACES, backend=b, out=np.empty((2, 3), np.float32)),
    "out dtype": lambda b: clnormals.sphere_normals(VERTICES, backend=b, out=np.empty(VERTICES.shape)),
    "diagonal": lambda b: clnormals.grid_normals(GRID_POINTS, diagonal="left", backend=b),
    "diagonal type": lambda b: clnormals.grid_normals(GRID_POINTS, diagonal=1, backend=b),
    "center": lambda b: clnormals.sphere_normals(VERTICES, center=(0, 0), backend=b),
    "signs": lambda b: clnormals.sphere_normals(VERTICES, signs=np.zeros(len(VERTICES)), backend=b),
    "matrix": lambda b: clnormals.transform_normals(SPHERE_NORMALS, np.eye(2), backend=b),
    "step": lambda b: clnormals.implicit_normals(VERTICES, "sphere", step=0.0, backend=b),
    "builtin parameter": lambda b: clnormals.implicit_normals(VERTICES, "sphere", params={"r": 1.0}, backend=b),
    "frames": lambda b: clnormals.vertex_normals_batch(FRAMES[:, :5], TOPOLOGY, backend=b),
    "topology size": lambda b: clnormals.vertex_normals(VERTICES[:5], TOPOLOGY, backend=b),
    "concavity faces": lambda b: clnormals.concavity_signs(VERTICES, FACES.astype(float), backend=b),
}


@pytest.mark.parametrize("name", sorted(BAD_CALLS))
def test_both_backends_refuse_bad_input_alike(name, queue):
    caught = []
    for backend in clnormals.BACKENDS:
        with pytest.raises((TypeError, ValueError)) as error:
            BAD_CALLS[name](backend)
        caught.append((type(error.value), str(error.value)))
    assert caught[0] == caught[1]


@pytest.mark.parametrize("backend", clnormals.BACKENDS)
def test_out_beside_the_input_in_one_buffer_is_not_an_overlap(backend, queue):
    """The overlap test is exact: an out that starts where the positions end,
    in the same buffer, is taken (and gets the same normals as a new array)."""
    positions, out = _overlapping(VERTICES.shape, VERTICES.shape, shift=0)
    positions[...] = VERTICES
    result = clnormals.vertex_normals(positions, FACES, backend=backend, out=out)
    assert result is out
    assert np.array_equal(out, clnormals.vertex_normals(VERTICES, FACES, backend=backend))
    # a soup is welded into new arrays before any kernel runs: its out may be the input itself
    soup = _in_place(lambda t, out: clnormals.soup_normals(t, backend=backend, out=out), SOUP.astype(np.float32))
    assert np.array_equal(soup, clnormals.soup_normals(SOUP, backend=backend))


def test_the_same_mistake_raises_the_same_type_everywhere():
    """A non-str option is a TypeError, an unknown str a ValueError, for every option."""
    options = [
        lambda v: clnormals.vertex_normals(VERTICES, FACES, weighting=v),
        lambda v: clnormals.corner_normals(VERTICES, FACES, rule=v),
        lambda v: clnormals.vertex_normals(VERTICES, FACES, backend=v),
        lambda v: clnormals.vertex_normals(VERTICES, FACES, method=v),
        lambda v: clnormals.grid_normals(GRID_POINTS, diagonal=v),
        lambda v: clnormals.Topology(FACES, len(VERTICES), reorder=v),
    ]
    for call in options:
        with pytest.raises(TypeError, match="must be a str, one of"):
            call(1)
        with pytest.raises(ValueError, match="must be one of"):
            call("no-such-option")


def test_numpy_refuses_what_only_opencl_can_run():
    with pytest.raises(ValueError, match="needs the OpenCL backend"):
        clnormals.implicit_normals(VERTICES, "dot(p, p) - 1.0f", backend="numpy")
    with pytest.raises(ValueError, match="needs the OpenCL backend"):
        clnormals.implicit_normals(VERTICES, "sphere", grad="2.0f * p", backend="numpy")
    with clnormals.NormalsPipeline(TOPOLOGY, backend="numpy") as pipe, pytest.raises(ValueError, match="device"):
        pipe.submit(VERTICES, out="device")


def test_backends_take_exactly_the_same_arguments(queue):
    opencl = backends.get("opencl", queue)
    for operation in backends.OPERATIONS:

        def shape(function):
            return [(p.name, p.kind, p.default) for p in inspect.signature(function).parameters.values()]

        assert shape(getattr(specification, operation)) == shape(getattr(opencl, operation)), operation
    assert backends.get("numpy") is specification


def test_a_trimesh_is_accepted_wherever_vertices_and_faces_are():
    mesh = trimesh.Trimesh(VERTICES, FACES, process=False)
    pairs = [
        (
            lambda m: clnormals.face_normals(m, backend="numpy"),
            lambda: clnormals.face_normals(VERTICES, FACES, backend="numpy"),
        ),
        (
            lambda m: clnormals.concavity_signs(m, backend="numpy"),
            lambda: clnormals.concavity_signs(VERTICES, FACES, backend="numpy"),
        ),
        (
            lambda m: clnormals.sphere_normals(m, backend="numpy"),
            lambda: clnormals.sphere_normals(VERTICES, backend="numpy"),
        ),
        (lambda m: clnormals.fit_sphere(m)[0], lambda: clnormals.fit_sphere(VERTICES)[0]),
        (lambda m: clnormals.reorder_mesh(m)[1], lambda: clnormals.reorder_mesh(VERTICES, FACES)[1]),
        (lambda m: clnormals.Topology(m).faces, lambda: clnormals.Topology(FACES, len(VERTICES)).faces),
        (lambda m: clnormals.diagnose(m).counts(), lambda: clnormals.diagnose(VERTICES, FACES).counts()),
    ]
    for with_mesh, with_arrays in pairs:
        assert np.array_equal(np.asarray(with_mesh(mesh)), np.asarray(with_arrays()))
    corners = clnormals.corner_normals(mesh, backend="numpy")
    split = clnormals.split_vertices(mesh, corner_normals=corners)
    assert all(
        np.array_equal(a, b) for a, b in zip(split, clnormals.split_vertices(VERTICES, FACES, corners), strict=True)
    )
    error = clnormals.approximation_error(mesh, None, SPHERE_NORMALS, backend="numpy")
    expected = clnormals.approximation_error(VERTICES, FACES, SPHERE_NORMALS, backend="numpy")
    assert all(np.array_equal(error[key], expected[key]) for key in expected)


def test_only_the_opencl_backend_imports_pyopencl():
    """Importing clnormals and computing on the numpy backend loads no OpenCL."""
    code = (
        "import sys, numpy as np, clnormals, clnormals.cli, clnormals.metrics, clnormals.convert\n"
        "clnormals.vertex_normals(np.eye(3), [[0, 1, 2]], backend='numpy')\n"
        "with clnormals.NormalsPipeline(clnormals.Topology([[0, 1, 2]], 3), backend='numpy') as pipe:\n"
        "    pipe.compute(np.eye(3))\n"
        "print('pyopencl' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
