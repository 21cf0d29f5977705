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

METHODS = ("auto", "clusters", "ring", "fused", "gather", "stream")
"""How the OpenCL backend computes vertex normals (see ``vertex_normals``)."""

DIAGONALS = ("main", "anti")
"""Grid quad splits: ``main`` along (i, j)-(i+1, j+1), ``anti`` along (i, j+1)-(i+1, j)."""

REORDERINGS = (None, "rcm")
"""Internal vertex orders of a Topology: the caller's, or reverse Cuthill-McKee."""

OUTPUTS = ("host", "device")
"""Where NormalsPipeline results go, besides an array of the caller's."""

MAX_VERTICES = 2**31 - 1
"""Vertex indices are int32 on the device."""

SAFE_MAGNITUDE = (2.0**-6, 2.0**29)
"""Largest |coordinate| range the kernels take as given.  Kernels square
cross products of coordinate differences in float32 (max 3.4e38, smallest
normal 1.2e-38): with |x| <= 2**29, |c|**2 stays below 2**124, and with a
largest |x| >= 2**-6 every edge float32 can resolve (>= 2**-30) keeps |c|**2
normal.  Positions outside it are scaled by an exact power of two
(``positions``)."""

CENTER_RATIO = 16.0
"""float64 positions whose mean lies farther from the origin than this many
times their RMS spread are centred (in float64) before rounding to float32."""

SAMPLE_ROWS = 1024
"""Rows of the evenly strided sample that decides whether to centre."""


SERIAL_DOT = 8192
"""Most elements of one ``np.dot`` in these checks.  numpy's OpenBLAS runs a
longer float64 dot on its thread pool, whose workers then spin for tens of
ms: here, on 2 cores, a 60 ms PoCL kernel started right after one ran 82-93
ms.  Dots of this length stay on the calling thread."""


def sum_of_squares(flat: np.ndarray) -> float:
    """sum(flat ** 2) of a 1-D float array, in one pass and on this thread,
    accumulated in ``flat``'s dtype (inf when that overflows, NaN with a
    NaN in ``flat``); call it under np.errstate(over=..., invalid=...)."""
    n = flat.size
    if n <= SERIAL_DOT:
        return float(np.dot(flat, flat)) if n else 0.0
    whole = n - n % SERIAL_DOT
    rows, tail = flat[:whole].reshape(-1, SERIAL_DOT), flat[whole:]
    row_sums = _row_dots(rows)
    return float(row_sums.sum(dtype=row_sums.dtype)) + float(np.dot(tail, tail))


def _row_dots(rows: np.ndarray) -> np.ndarray:
    """Each row's dot with itself (one BLAS dot per row, numpy >= 2)."""
    vecdot = getattr(np, "vecdot", None)
    return vecdot(rows, rows) if vecdot is not None else np.einsum("ij,ij->i", rows, rows)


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
    """``np.asarray(value)``; TypeError unless it holds real, non-boolean
    numbers, ValueError for a masked array with masked values (np.asarray
    would drop the mask)."""
    unmasked(value, name)
    array = np.asarray(value)
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise TypeError(f"{name} must hold real numbers; found dtype {array.dtype}")
    return array


def unmasked(value, name: str) -> None:
    """ValueError if ``value`` is a numpy masked array with a masked element."""
    if isinstance(value, np.ma.MaskedArray) and np.ma.is_masked(value):
        raise ValueError(
            f"{name} has {int(np.ma.count_masked(value))} masked values: fill them (.filled()) "
            "or drop their rows first; a mask is not a mesh operation"
        )


def as_float32(array: np.ndarray) -> np.ndarray:
    """C-contiguous float32 (a copy only when a conversion is needed)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(array, dtype=np.float32)


def finite(array: np.ndarray, name: str, locate) -> np.ndarray:
    """Return ``array`` (float32) if every value is finite, else raise
    ValueError; ``locate(bad)`` describes the first offending place of a
    boolean mask of bad values."""
    flat = array.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):
        squares = sum_of_squares(flat)
    # a finite sum of squares means every value is finite (one BLAS pass);
    # an overflowing one needs the min and max (NaN propagates through both)
    if np.isfinite(squares) or np.isfinite(_magnitude(array)):
        return array
    raise ValueError(f"{name} must be finite in float32; {locate(~np.isfinite(array))}")


def reference_point(data: np.ndarray) -> np.ndarray | None:
    """The float64 (D,) mean of an evenly strided sample of the (N, D)
    ``data``, if it lies farther than CENTER_RATIO times the sample's RMS
    spread from the origin (rounding to float32 would then lose more than
    ~4 bits of the mesh's own extent); else None.  Within the ratio every
    point lies within (CENTER_RATIO + 1) extents of the origin."""
    sample = np.ascontiguousarray(data[:: max(1, len(data) // SAMPLE_ROWS)], dtype=np.float64)
    if not len(sample):
        return None
    flat = sample.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        # BLAS passes (a dot, a gemv): numpy's axis-0 reductions cost ~10x more on such small arrays
        mean_square = float(np.dot(flat, flat)) / len(sample)
        scale = 1.0
        if not 1e-280 < mean_square < 1e280:  # squares over- or underflow: decide on the sample scaled to ~1
            scale = _magnitude(flat)
            if not (np.isfinite(scale) and scale > 0):
                return None  # no offset to remove (a non-finite value is reported by the caller)
            flat = flat / scale
            mean_square = float(np.dot(flat, flat)) / len(sample)
        mean = np.full(len(sample), 1.0 / len(sample)) @ flat.reshape(sample.shape)
    offset = float(mean @ mean)
    # the spread by cancellation: far from the origin it is noise far below
    # offset / CENTER_RATIO**2, so the decision stands
    return mean * scale if offset > CENTER_RATIO**2 * (mean_square - offset) else None


def _magnitude(data: np.ndarray) -> float:
    """max |value| of ``data``, or NaN when a value is not finite."""
    if not data.size:
        return 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        low, high = float(data.min()), float(data.max())
    return max(-low, high) if np.isfinite(low) and np.isfinite(high) else float("nan")


def safe_frame(array: np.ndarray, name: str, locate, *, columns: int, extra: float = 0.0):
    """The frame in which the kernels' float32 products neither overflow nor
    underflow (docs/algorithms.md, "Scale and offset"): float64 (and
    integer) data far from the origin relative to their spread are centred
    on a float64 reference point; then, if the largest magnitude (``extra``
    included: a heightfield's spacing) lies outside SAFE_MAGNITUDE,
    everything is multiplied by the exact power of two ``2**exponent`` that
    brings it into [0.5, 1).

    Parameters
    ----------
    array : real array whose last ``columns`` values per row form a point
    name, locate : for the error on a non-finite value (``locate(mask)``
        describes its first place in ``array``, the caller's own values)
    extra : a magnitude scaled with the data (0: none)

    Returns
    -------
    (data, center, exponent): ``data`` C-contiguous, float32 for float32
    input (``array`` itself when nothing changes), else float64;
    ``center`` the (columns,) float64 point subtracted, or None.
    """
    if array.dtype == np.float32:
        data, center = np.ascontiguousarray(array), None
    else:
        data, center = _float64_and_center(array, columns)
        if center is not None:
            data = (data.reshape(-1, columns) - center).reshape(data.shape)
    flat = data.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):
        squares = sum_of_squares(flat)
    exponent = 0
    if not _in_safe_range(squares, flat.size, extra):
        low, high = SAFE_MAGNITUDE
        magnitude = _magnitude(data)
        if not np.isfinite(magnitude):
            raise ValueError(f"{name} must be finite; {locate(~np.isfinite(array))}")
        magnitude = max(magnitude, extra)
        if magnitude > 0 and not low <= magnitude <= high:
            exponent = -int(np.frexp(magnitude)[1])  # magnitude * 2**exponent in [0.5, 1)
    if exponent:  # exact in float64, and in float32 down to subnormals
        limit = np.finfo(data.dtype).maxexp - 2  # 2**exponent a normal number of data's dtype
        if -limit <= exponent <= limit:
            data = data * data.dtype.type(2.0**exponent)  # ~6x faster here than np.ldexp
        else:
            data = np.ldexp(data, exponent)
    return data, center, exponent


def _float64_and_center(array: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray | None]:
    """``array`` as float64 C-contiguous, and the point its rows are to be
    centred on (``reference_point``), or None: how safe_frame centres, for
    it and for safe_float32's one-pass route."""
    data = np.ascontiguousarray(array, dtype=np.float64)
    return data, reference_point(data.reshape(-1, columns))


def enters_unchanged(magnitude: float) -> bool:
    """Whether float32 positions whose largest |coordinate| is ``magnitude``
    (NaN or inf for a value that is not) enter the kernels as they are:
    exactly where safe_frame leaves float32 data unchanged (exponent 0)."""
    low, high = SAFE_MAGNITUDE
    return magnitude == 0.0 or low <= magnitude <= high


def _in_safe_range(squares: float, n: int, extra: float) -> bool:
    """Whether ``n`` values whose squares sum to ``squares`` (and ``extra``)
    certainly lie within SAFE_MAGNITUDE: one pass decides the common case,
    as sqrt(squares / n) <= max|x| <= sqrt(squares)."""
    low, high = SAFE_MAGNITUDE
    return n * low**2 <= squares <= high**2 and (extra == 0.0 or low <= extra <= high)


def safe_float32(array: np.ndarray, name: str, locate, *, columns: int, extra: float = 0.0, out=None):
    """``array`` in its ``safe_frame``, rounded to float32.

    Parameters
    ----------
    array, name, locate, columns, extra : as for ``safe_frame``
    out : float32 C-contiguous array of ``array``'s shape to write, or None

    Returns
    -------
    (float32 C-contiguous array, exponent): ``array`` itself when it is
    float32 C-contiguous and needs no change (and ``out`` is None).
    """
    if array.dtype != np.float32:
        rounded = _rounded_if_in_range(array, columns, extra, out)
        if rounded is not None:
            return rounded, 0
    data, _, exponent = safe_frame(array, name, locate, columns=columns, extra=extra)
    if out is not None:
        np.copyto(out, data, casting="unsafe")
        return out, exponent
    # in range now: the conversion cannot overflow (and needs no errstate, ~4 us)
    return np.ascontiguousarray(data, dtype=np.float32), exponent


def _rounded_if_in_range(array: np.ndarray, columns: int, extra: float, out) -> np.ndarray | None:
    """The common case of safe_float32 for non-float32 ``array``: centred
    in float64 as safe_frame centres it and rounded to float32 in one pass,
    then checked in float32 (half the bytes of a float64 check).  The same
    bits as safe_frame's route when no scaling is needed; None when it is,
    or when a value is not finite (safe_frame then decides, from the
    caller's own values)."""
    data, center = _float64_and_center(array, columns)
    rounded = out if out is not None else np.empty(data.shape, np.float32)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        if center is None:
            np.copyto(rounded, data, casting="unsafe")
        else:  # float64 difference, rounded once on output
            np.subtract(data.reshape(-1, columns), center, out=rounded.reshape(-1, columns), casting="unsafe")
        squares = sum_of_squares(rounded.reshape(-1))
    return rounded if _in_safe_range(squares, rounded.size, extra) else None


def positions(value, name: str = "vertices", out=None) -> tuple[np.ndarray, int]:
    """Coerce vertex positions for a normal computation (normals do not
    change under translation and positive scaling).

    Parameters
    ----------
    value : (V, 3) array_like of a real, non-boolean dtype; any finite values
    name : str, used in error messages
    out : (V, 3) float32 C-contiguous array to write, or None

    Returns
    -------
    ((V, 3) float32 C-contiguous positions, exponent): the positions, perhaps
    centred and multiplied by ``2**exponent`` (``safe_float32``).
    """
    array = _vertex_array(value, name)
    return safe_float32(array, name, row_locator(array), columns=3, out=out)


def plain_float32_rows(value) -> np.ndarray | None:
    """``value``'s memory as a plain numpy array, if ``value`` is a numpy
    array (a subclass such as trimesh's TrackedArray too, but not a masked
    array) of (V, 3) float32, C-contiguous, with 1 <= V <= MAX_VERTICES:
    what ``positions`` would take unconverted, its range still unchecked;
    else None."""
    if not isinstance(value, np.ndarray) or isinstance(value, np.ma.MaskedArray):
        return None
    if value.dtype != np.float32 or value.ndim != 2 or value.shape[1] != 3 or not value.flags.c_contiguous:
        return None
    return np.asarray(value) if 0 < value.shape[0] <= MAX_VERTICES else None


def row_locator(array: np.ndarray):
    """``locate(bad)`` for the errors above: the first row of the (N, 3)
    ``array`` with a bad value (``bad``: a boolean mask of its shape), with
    the caller's own values, and how many such rows there are."""

    def locate(bad: np.ndarray) -> str:
        rows = bad.any(axis=1)
        row = int(np.argmax(rows))
        return f"row {row} is {array[row].tolist()} (found {int(rows.sum())} such rows)"

    return locate


def _vertex_array(value, name: str) -> np.ndarray:
    array = real_array(value, name)
    if array.size == 0 and array.ndim == 1:
        array = array.reshape(0, 3)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (V, 3); found shape {array.shape}")
    if array.shape[0] > MAX_VERTICES:
        raise ValueError(f"{name}: at most {MAX_VERTICES} vertices are supported; found {array.shape[0]}")
    return array


def vertices(value, name: str = "vertices") -> np.ndarray:
    """Coerce vertex positions as given (no change of frame: for results in
    the caller's coordinates, such as welded points or a fitted sphere).

    Parameters
    ----------
    value : (V, 3) array_like of a real, non-boolean dtype
    name : str, used in error messages

    Returns
    -------
    (V, 3) float32, C-contiguous (a copy only when a conversion is needed),
    finite after rounding to float32.
    """
    array = as_float32(_vertex_array(value, name))
    return finite(array, name, row_locator(array))


def triangles(value) -> tuple[tuple[int, ...], np.ndarray]:
    """A triangle soup: its shape, (T, 3, 3) or (3T, 3), and its corners as
    (3T, 3) float32 ``positions`` (perhaps centred and scaled: only normals
    are computed from them)."""
    array = real_array(value, "triangles")
    if not (array.ndim == 3 and array.shape[1:] == (3, 3)) and not (
        array.ndim == 2 and array.shape[1] == 3 and array.shape[0] % 3 == 0
    ):
        raise ValueError(f"triangles must have shape (T, 3, 3) or (3T, 3); found shape {array.shape}")
    return array.shape, positions(array.reshape(-1, 3), "triangles")[0]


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


def output(value, shape: tuple[int, ...], name: str = "out", dtype=np.float32, *, reads=()) -> np.ndarray | None:
    """None, or a writable C-contiguous array of ``dtype`` (float32) and
    exactly ``shape`` that shares no memory with any array of ``reads`` (the
    call's inputs and its other outputs: kernels read and write them while
    writing ``value``, so that an overlap would give silently wrong results)."""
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
    for read in reads:
        # the bounds first (O(1)); the exact test only where they overlap
        if isinstance(read, np.ndarray) and np.may_share_memory(value, read) and np.shares_memory(value, read):
            raise ValueError(f"{name} shares memory with another array of this call: pass a separate array")
    return value


def output_or_new(value, shape: tuple[int, ...], name: str = "out", dtype=np.float32, *, reads=()) -> np.ndarray:
    """``output(value, ...)``, or a new uninitialised array of that shape and
    dtype when value is None (every element is then written by a backend)."""
    checked = output(value, shape, name, dtype, reads=reads)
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
    """(dx, dy), each a finite real number > 0, as floats (a heightfield's
    frames are scaled with their spacing: ``grid_heights``)."""
    try:
        dx, dy = value
    except (TypeError, ValueError):
        raise TypeError(f"spacing must be (dx, dy); found {value!r}") from None
    steps = []
    for name, step in (("dx", dx), ("dy", dy)):
        step = real_number(step, f"spacing {name}")
        if not step > 0.0:
            raise ValueError(f"spacing {name} must be > 0; found {step}")
        steps.append(step)
    return (steps[0], steps[1])


def grid_points(value, name: str = "points") -> np.ndarray:
    """(H, W, 3) grid points as (H, W, 3) float32 C-contiguous ``positions``
    (perhaps centred and scaled)."""
    unmasked(value, name)
    array = np.asarray(value)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"{name} must have shape (H, W, 3); found shape {array.shape}")
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{name} needs at least one row and one column; found shape {array.shape}")
    return positions(array.reshape(-1, 3), name)[0].reshape(array.shape)


def grid_heights(value, spacing: tuple[float, float], name: str = "heights", out=None):
    """Heights of a heightfield and the spacing to use with them.

    Parameters
    ----------
    value : (H, W) real array_like, any finite values
    spacing : (dx, dy) as validated by ``spacing``
    out : (H, W) float32 C-contiguous array to write, or None

    Returns
    -------
    ((H, W) float32 C-contiguous heights, (dx, dy)): float64 heights far
    from zero relative to their spread are centred, and heights and spacing
    are scaled together by an exact power of two when their largest
    magnitude is outside SAFE_MAGNITUDE (``safe_float32``).
    """
    array = real_array(value, name)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{name} must have shape (H, W) with H, W >= 1; found shape {array.shape}")

    def locate(bad: np.ndarray) -> str:
        i, j = np.unravel_index(int(np.argmax(bad)), array.shape)
        return f"{name}[{i}, {j}] is {array[i, j]} (found {int(bad.sum())} such values)"

    heights, exponent = safe_float32(array, name, locate, columns=1, extra=max(spacing), out=out)
    # rounded as the kernels take it, so that both backends use the same spacing
    return heights, tuple(float(np.float32(np.ldexp(step, exponent))) for step in spacing)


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


def frame_values(frame: np.ndarray, out=None, spacing=None) -> tuple[np.ndarray, tuple | None]:
    """A NormalsPipeline frame made safe for float32 (``positions``, or
    ``grid_heights`` with a heightfield's ``spacing``), written into ``out``
    (float32, the frame's shape) if given.  Returns (frame, spacing to use,
    None for points)."""
    if spacing is not None:
        return grid_heights(frame, spacing, "heights", out=out)
    flat = positions(frame.reshape(-1, 3), "vertices", None if out is None else out.reshape(-1, 3))[0]
    return flat.reshape(frame.shape), None
