"""Where user arguments are checked and coerced.

Every public function validates its arguments here once; the backends then
trust what they are given.  What stays beside its function is only what
relates that function's own arguments to each other (corner normals of the
faces' shape) or parses them (an implicit expression's parameters:
clnormals.implicit).  Failures raise ``TypeError`` for a wrong kind of
object or dtype and ``ValueError`` for a wrong shape or value, with a
message that names the argument, what was expected and what was found.  The
option lists below are the only copies: the command's ``choices=`` use them.
"""

from __future__ import annotations

import numpy as np

WEIGHTINGS = ("uniform", "area", "angle", "max")
"""Vertex-normal weightings (docs/algorithms.md); ``area`` is the default."""

RULES = ("cone", "fan")
"""Crease rules for corner normals (docs/algorithms.md); ``cone`` is the default."""

BACKENDS = ("opencl", "numpy")
"""``opencl``: the kernels in kernels/; ``numpy``: the float64 specification."""

METHODS = ("auto", "clusters", "fused", "gather", "stream")
"""How the OpenCL backend computes vertex normals (see ``vertex_normals``)."""

DIAGONALS = ("main", "anti")
"""Grid quad splits: ``main`` along (i, j)-(i+1, j+1), ``anti`` along (i, j+1)-(i+1, j)."""

REORDERINGS = (None, "rcm")
"""Internal vertex orders of a Topology: the caller's, or reverse Cuthill-McKee."""

OUTPUTS = ("host", "device")
"""Where NormalsPipeline results go, besides an array of the caller's."""

MAX_VERTICES = 2**31 - 1
"""Vertex indices are int32 on the device."""

MAX_COORDINATE = 2.0**29
"""Largest accepted |coordinate| (~5.4e8).  Kernels square cross products of
coordinate differences in float32 (max 3.4e38): with edges up to 2**30.8,
|c|**2 stays below 2**124."""


def choice(value, name: str, options: tuple) -> str | None:
    """Return ``value`` if it is one of ``options``; else TypeError for a
    value that is not a str (nor an allowed None), ValueError for another str."""
    if value is None and None in options:
        return None
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a str, one of {options}; found {type(value).__name__}")
    if value not in options:
        raise ValueError(f"{name} must be one of {options}; found {value!r}")
    return value


def weighting(value: str) -> str:
    """One of WEIGHTINGS."""
    return choice(value, "weighting", WEIGHTINGS)


def rule(value: str) -> str:
    """One of RULES."""
    return choice(value, "rule", RULES)


def backend(value: str) -> str:
    """One of BACKENDS."""
    return choice(value, "backend", BACKENDS)


def method(value: str) -> str:
    """One of METHODS."""
    return choice(value, "method", METHODS)


def diagonal(value: str) -> str:
    """One of DIAGONALS."""
    return choice(value, "diagonal", DIAGONALS)


def reorder(value: str | None) -> str | None:
    """One of REORDERINGS."""
    return choice(value, "reorder", REORDERINGS)


def real_number(value, name: str) -> float:
    """A finite real number (not a bool), as a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number; found {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite; found {value}")
    return value


def crease_angle(value) -> float:
    """A crease angle in degrees, in [0, 180]."""
    value = real_number(value, "crease_angle")
    if not 0.0 <= value <= 180.0:
        raise ValueError(f"crease_angle must be in [0, 180] degrees; found {value}")
    return value


def tolerance(value) -> float:
    """A welding tolerance (fraction of the bounding-box diagonal), >= 0."""
    value = real_number(value, "tolerance")
    if value < 0.0:
        raise ValueError(f"tolerance must be >= 0 (a fraction of the bounding-box diagonal); found {value}")
    return value


def real_array(value, name: str) -> np.ndarray:
    """``np.asarray(value)``; TypeError unless it holds real, non-boolean numbers."""
    array = np.asarray(value)
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise TypeError(f"{name} must hold real numbers; found dtype {array.dtype}")
    return array


def as_float32(array: np.ndarray) -> np.ndarray:
    """C-contiguous float32 (a copy only when a conversion is needed)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(array, dtype=np.float32)


def finite_in_range(array: np.ndarray, name: str, locate) -> np.ndarray:
    """Return the float32 ``array`` if every value is finite and at most
    ``MAX_COORDINATE`` in magnitude, else raise ValueError; ``locate(bad)``
    describes the first offending place of a boolean mask of bad values."""
    # fast path, one BLAS pass: a finite sum of squares at most 2**57 means
    # every value is finite and |x| <= 2**28.5 (NaN and Inf make the sum
    # NaN or Inf); measured ~3x faster here than min and max
    flat = array.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):
        squares = float(np.dot(flat, flat)) if flat.size else 0.0
    if squares <= 2.0**57:
        return array
    # two whole-array reductions (NaN propagates through min/max) instead of
    # per-element checks, which cost ~70 ms at 2M vertices; places only on failure
    low, high = (float(array.min()), float(array.max())) if array.size else (0.0, 0.0)
    if not (np.isfinite(low) and np.isfinite(high)):
        raise ValueError(f"{name} must be finite in float32; {locate(~np.isfinite(array))}")
    if max(-low, high) > MAX_COORDINATE:
        raise ValueError(
            f"{name} must satisfy |coordinate| <= {MAX_COORDINATE:.3g} (float32 products would overflow); "
            f"{locate(np.abs(array) > MAX_COORDINATE)}"
        )
    return array


def vertices(value, name: str = "vertices") -> np.ndarray:
    """Coerce vertex positions.

    Parameters
    ----------
    value : (V, 3) array_like of a real, non-boolean dtype
    name : str, used in error messages

    Returns
    -------
    (V, 3) float32, C-contiguous (a copy only when a conversion is needed).
    The values must be finite after rounding to float32 and at most
    ``MAX_COORDINATE`` in magnitude.
    """
    array = real_array(value, name)
    if array.size == 0 and array.ndim == 1:
        array = array.reshape(0, 3)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (V, 3); found shape {array.shape}")
    if array.shape[0] > MAX_VERTICES:
        raise ValueError(f"{name}: at most {MAX_VERTICES} vertices are supported; found {array.shape[0]}")
    array = as_float32(array)

    def locate(bad: np.ndarray) -> str:
        rows = bad.any(axis=1)
        row = int(np.argmax(rows))
        return f"row {row} is {array[row].tolist()} (found {int(rows.sum())} such rows)"

    return finite_in_range(array, name, locate)


def triangles(value) -> tuple[tuple[int, ...], np.ndarray]:
    """A triangle soup: its shape, (T, 3, 3) or (3T, 3), and its corners as
    (3T, 3) float32 checked as ``vertices``."""
    array = real_array(value, "triangles")
    if not (array.ndim == 3 and array.shape[1:] == (3, 3)) and not (
        array.ndim == 2 and array.shape[1] == 3 and array.shape[0] % 3 == 0
    ):
        raise ValueError(f"triangles must have shape (T, 3, 3) or (3T, 3); found shape {array.shape}")
    return array.shape, vertices(array.reshape(-1, 3), "triangles")


def face_array(value, name: str = "faces") -> np.ndarray:
    """Coerce triangle indices without checking their range, for a consumer
    that checks it in its own pass (the one-shot kernel, or ``faces``).

    Parameters
    ----------
    value : (F, 3) array_like of an integer dtype (floats and bools are
        refused, not cast); an empty sequence means no faces.

    Returns
    -------
    (F, 3) int32 or int64, C-contiguous: the array itself when it already is
    one (no copy); other integer dtypes become int64, which holds every
    index in range (an unsigned value past int64's range wraps negative and
    is refused by the range check).
    """
    array = np.asarray(value)
    if array.size == 0 and array.ndim in (1, 2) and array.dtype != bool:
        if array.ndim == 1 or array.shape[1] == 3:
            return np.zeros((0, 3), dtype=np.int32)
    if not np.issubdtype(array.dtype, np.integer) or array.dtype == bool:
        raise TypeError(f"{name} must have an integer dtype; found dtype {array.dtype}")
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (F, 3); found shape {array.shape}")
    if 3 * array.shape[0] > MAX_VERTICES:
        raise ValueError(f"{name}: at most {MAX_VERTICES // 3} faces are supported; found {array.shape[0]}")
    dtype = array.dtype if array.dtype in (np.dtype(np.int32), np.dtype(np.int64)) else np.int64
    with np.errstate(over="ignore"):
        return np.ascontiguousarray(array, dtype=dtype)


def faces(value, n_vertices: int, name: str = "faces") -> np.ndarray:
    """Coerce triangle indices and check their range.

    Parameters
    ----------
    value : (F, 3) array_like of an integer dtype (floats and bools are
        refused, not cast); an empty sequence means no faces.
    n_vertices : int, every index must lie in ``[0, n_vertices)``

    Returns
    -------
    (F, 3) int32, C-contiguous.
    """
    if not 0 <= n_vertices <= MAX_VERTICES:
        raise ValueError(f"n_vertices must be in [0, {MAX_VERTICES}]; found {n_vertices}")
    array = face_array(value, name)
    # one whole-array reduction: the largest index read as unsigned, where
    # negatives wrap past every valid index (a per-element mask costs ~6x
    # more here); the offending faces are located only on failure
    unsigned = array.view(np.dtype(f"u{array.itemsize}"))
    if array.size and int(unsigned.max()) >= n_vertices:
        bad = ((array < 0) | (array >= n_vertices)).any(axis=1)
        face = int(np.argmax(bad))
        raise ValueError(
            f"{name} must index vertices in [0, {n_vertices}); face {face} is {array[face].tolist()} "
            f"(found {int(bad.sum())} such faces)"
        )
    return np.ascontiguousarray(array, dtype=np.int32)


def split_mesh(mesh_or_vertices, faces_or_topology, name: str = "faces_or_topology"):
    """Accept ``(vertices, faces_or_topology)`` or ``(trimesh.Trimesh, None)``.

    Returns the raw vertices and the faces or topology, still unvalidated.
    """
    if is_mesh(mesh_or_vertices):
        if faces_or_topology is not None:
            raise TypeError("pass either a trimesh.Trimesh alone, or vertices and faces; found a mesh and faces")
        return mesh_or_vertices.vertices, mesh_or_vertices.faces
    if faces_or_topology is None:
        raise TypeError(f"{name} is required unless a trimesh.Trimesh is given")
    return mesh_or_vertices, faces_or_topology


def is_mesh(value) -> bool:
    """Whether ``value`` looks like a ``trimesh.Trimesh`` (has vertices and faces)."""
    return hasattr(value, "vertices") and hasattr(value, "faces")


def vertices_of(value):
    """The vertices of a ``trimesh.Trimesh``, or ``value`` itself (for
    functions that take vertices only)."""
    return value.vertices if is_mesh(value) else value


def mesh_faces(value) -> tuple:
    """(faces, n_vertices) of a ``trimesh.Trimesh``; TypeError for anything else."""
    if not is_mesh(value):
        raise TypeError("n_vertices is required unless a trimesh.Trimesh is given")
    return value.faces, len(value.vertices)


def output(value, shape: tuple[int, ...], name: str = "out", dtype=np.float32) -> np.ndarray | None:
    """None, or a writable C-contiguous array of ``dtype`` (float32) and exactly ``shape``."""
    if value is None:
        return None
    if not isinstance(value, np.ndarray):
        raise TypeError(f"{name} must be a numpy.ndarray; found {type(value).__name__}")
    if value.dtype != dtype:
        raise TypeError(f"{name} must have dtype {np.dtype(dtype).name}; found {value.dtype}")
    if value.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; found {value.shape}")
    if not value.flags.c_contiguous or not value.flags.writeable:
        raise ValueError(f"{name} must be C-contiguous and writeable")
    return value


def output_or_new(value, shape: tuple[int, ...], name: str = "out", dtype=np.float32) -> np.ndarray:
    """``output(value, ...)``, or a new uninitialised array of that shape and
    dtype when value is None (every element is then written by a backend)."""
    checked = output(value, shape, name, dtype)
    return np.empty(shape, dtype) if checked is None else checked


def matches(topology, n_vertices: int, name: str = "vertices"):
    """``topology`` (a Topology or Grid) if it was built for ``n_vertices``
    vertices, else ValueError."""
    if topology.n_vertices != n_vertices:
        raise ValueError(f"{name} has {n_vertices} rows but the topology was built for {topology.n_vertices} vertices")
    return topology


# -- grids ---------------------------------------------------------------------------


def grid_shape(value) -> tuple[int, int]:
    """(H, W), two integers >= 1 with H * W <= MAX_VERTICES."""
    try:
        height, width = (int(n) for n in value)
    except (TypeError, ValueError):
        raise TypeError(f"shape must be (H, W), two integers; found {value!r}") from None
    if height < 1 or width < 1:
        raise ValueError(f"a grid needs at least one row and one column; found shape {(height, width)}")
    if height * width > MAX_VERTICES:
        raise ValueError(f"at most {MAX_VERTICES} grid vertices are supported; found {height * width}")
    return height, width


def wrap(value, shape: tuple[int, int]) -> tuple[bool, bool]:
    """(wrap rows, wrap columns) as bools; a wrapped axis needs >= 3 vertices."""
    try:
        rows, columns = value
    except (TypeError, ValueError):
        raise TypeError(f"wrap must be (bool, bool); found {value!r}") from None
    result = (bool(rows), bool(columns))
    for axis, (wrapped, size) in enumerate(zip(result, shape, strict=True)):
        if wrapped and size < 3:
            name = ("rows", "columns")[axis]
            raise ValueError(f"wrapping the {name} needs at least 3 of them; found {size}")
    return result


def spacing(value) -> tuple[float, float]:
    """(dx, dy), each in (0, MAX_COORDINATE] and non-zero in float32, as the
    float32-rounded values."""
    try:
        dx, dy = value
    except (TypeError, ValueError):
        raise TypeError(f"spacing must be (dx, dy); found {value!r}") from None
    steps = []
    for name, step in (("dx", dx), ("dy", dy)):
        step = real_number(step, f"spacing {name}")
        if not 0.0 < step <= MAX_COORDINATE or np.float32(step) == 0:
            raise ValueError(f"spacing {name} must be in (0, {MAX_COORDINATE:g}]; found {step}")
        steps.append(float(np.float32(step)))
    return (steps[0], steps[1])


def grid_points(value, name: str = "points") -> np.ndarray:
    """(H, W, 3) grid points as (H, W, 3) float32, C-contiguous, checked as ``vertices``."""
    array = np.asarray(value)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"{name} must have shape (H, W, 3); found shape {array.shape}")
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{name} needs at least one row and one column; found shape {array.shape}")
    return vertices(array.reshape(-1, 3), name).reshape(array.shape)


def grid_heights(value, name: str = "heights") -> np.ndarray:
    """(H, W) heights as (H, W) float32, C-contiguous, finite after rounding
    to float32 and at most MAX_COORDINATE in magnitude."""
    array = real_array(value, name)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{name} must have shape (H, W) with H, W >= 1; found shape {array.shape}")
    array = as_float32(array)

    def locate(bad: np.ndarray) -> str:
        i, j = np.unravel_index(int(np.argmax(bad)), array.shape)
        return f"{name}[{i}, {j}] is {array[i, j]} (found {int(bad.sum())} such values)"

    return finite_in_range(array, name, locate)


# -- approximations ------------------------------------------------------------------


def center(value, points: np.ndarray) -> np.ndarray:
    """(3,) float64: ``value`` (3 finite numbers), or the centroid of the
    (V, 3) ``points`` when it is None (the origin for no points)."""
    if value is None:
        return points.astype(np.float64).mean(axis=0) if len(points) else np.zeros(3)
    array = np.asarray(value, np.float64)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise ValueError(f"center must be 3 finite numbers; found {value!r}")
    return array


def signs(value, n_vertices: int) -> np.ndarray | None:
    """None, or (V,) int8 of +1 / -1."""
    if value is None:
        return None
    array = np.asarray(value)
    if array.shape != (n_vertices,):
        raise ValueError(f"signs must have shape ({n_vertices},); found {array.shape}")
    if not np.isin(array, (-1, 1)).all():
        raise ValueError("signs must be +1 or -1 (see concavity_signs)")
    return array.astype(np.int8)


def matrices(value) -> tuple[np.ndarray, bool]:
    """(K, 3, 3) float64 3x3 parts of a (3, 3), (4, 4), (K, 3, 3) or (K, 4, 4)
    finite matrix argument, and whether a batch was given."""
    array = np.asarray(value, np.float64)
    if array.ndim not in (2, 3) or array.shape[-2:] not in ((3, 3), (4, 4)):
        raise ValueError(f"matrix must have shape (3, 3), (4, 4), (K, 3, 3) or (K, 4, 4); found {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError("matrix must be finite")
    return array.reshape(-1, *array.shape[-2:])[:, :3, :3], array.ndim == 3


def positive_step(value, name: str = "step") -> float:
    """A real number > 0 that stays non-zero in float32."""
    value = real_number(value, name)
    if not value > 0 or np.float32(value) == 0:
        raise ValueError(f"{name} must be > 0; found {value}")
    return value


def positive_integer(value, name: str) -> int:
    """An int (not a bool) >= 1."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer; found {value!r}")
    return int(value)


# -- frames of a deforming mesh ------------------------------------------------------


def host_frame(value, frame_shape: tuple[int, ...], copy: bool) -> np.ndarray:
    """A numpy frame for NormalsPipeline: float32 or float64 of exactly
    ``frame_shape``; with ``copy=False`` float32 and C-contiguous (numpy 2's
    meaning of copy=False: no copy may be needed).  Values are checked later,
    after rounding to float32 (``vertices``, ``grid_heights``)."""
    if not isinstance(value, np.ndarray):
        raise TypeError(f"vertices must be a numpy.ndarray or pyopencl.array.Array; found {type(value).__name__}")
    if value.dtype not in (np.float32, np.float64):
        raise TypeError(f"vertices must have dtype float32 or float64; found {value.dtype}")
    if value.shape != frame_shape:
        raise ValueError(f"vertices must have shape {frame_shape}; found {value.shape}")
    if not copy and (value.dtype != np.float32 or not value.flags.c_contiguous):
        raise ValueError(
            "copy=False needs a float32 C-contiguous frame (a copy would be needed); "
            f"found {value.dtype}, C-contiguous={value.flags.c_contiguous}"
        )
    return value


def frame_values(frame: np.ndarray, heights: bool) -> np.ndarray:
    """Finite and in range after rounding to float32 (``frame``: float32)."""
    if heights:
        return grid_heights(frame, "heights")
    return vertices(frame.reshape(-1, 3), "vertices").reshape(frame.shape)
