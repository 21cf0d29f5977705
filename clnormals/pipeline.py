"""NormalsPipeline: normals of a deforming mesh, frame after frame, with the
topology kept on the device and transfers overlapping the kernels
(docs/algorithms.md, "How it works").

This module is the public front: it validates options and frames and hands
each frame to its backend's frame engine.  The OpenCL engine
(clnormals.backends.opencl.pipeline) double-buffers: frame k + 1 uploads
while frame k computes.  The numpy backend computes each frame as it is
submitted, with the float64 specification, so the same loop runs (slowly)
without OpenCL.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Iterable, Iterator

import numpy as np

from . import validate
from .backends import numpy as specification
from .grid import Grid
from .topology import Topology


class PendingNormals:
    """The normals of one submitted frame, possibly still being computed.

    Attributes
    ----------
    event : pyopencl.Event, complete when the normals are written (for
        device users: pass it in ``wait_for``); None with backend="numpy",
        whose frames are computed when submitted
    """

    def __init__(self, event, value, finish=None, unsafe=None):
        self.event = event
        self._value = value
        self._finish = finish  # makes a mapped host result visible, once
        self._unsafe = unsafe  # (1,) int32 read back with a device frame's result
        self._lock = threading.Lock()

    @property
    def unsafe_rows(self) -> int:
        """How many rows of a device frame (``pyopencl.array.Array``) had a
        non-finite value or one beyond 2**29 in magnitude (waits for the
        frame).  Device frames are neither checked nor scaled on the host:
        the normals of such a row's neighbours are written as (0, 0, 0),
        never NaN.  0 for numpy frames, which are checked (ValueError) and
        scaled as needed when submitted."""
        self.result()
        return 0 if self._unsafe is None else int(self._unsafe[0])

    def done(self) -> bool:
        """True when the normals are written (does not wait)."""
        if self.event is None:
            return True
        from .backends.opencl.buffers import completed

        return completed(self.event)

    def result(self):
        """Wait for this frame only and return its normals: a numpy array that
        belongs to the caller (``out="host"``) or a ``pyopencl.array.Array``
        (``out="device"``).  Calling it again returns the same object."""
        with self._lock:
            if self.event is not None:
                self.event.wait()
            if self._finish is not None:
                self._finish()
                self._finish = None
            return self._value


class _Immediate:
    """The numpy backend's frames: each computed by the specification when
    submitted (float64, written into the float32 result)."""

    def __init__(self, topology, frame_shape, shape, *, weighting, crease_angle, rule):
        self.topology, self.frame_shape, self.shape = topology, frame_shape, shape
        self.weighting, self.crease_angle, self.rule = weighting, crease_angle, rule
        self.spacing = topology.spacing if isinstance(topology, Grid) else None

    def submit(self, vertices, target, copy: bool):
        frame = validate.host_frame(vertices, self.frame_shape, copy)
        frame, spacing = validate.frame_values(frame, spacing=self.spacing)
        value = np.empty(self.shape, np.float32) if isinstance(target, str) else target
        if isinstance(self.topology, Grid):
            grid = self.topology if spacing is None else self.topology.with_spacing(spacing)
            specification.grid_normals(frame, grid, self.weighting, out=value)
        elif self.crease_angle is None:
            specification.vertex_normals(frame, self.topology, self.weighting, out=value)
        else:
            specification.corner_normals(frame, self.topology, self.crease_angle, self.weighting, self.rule, out=value)
        return None, value, None, None

    def wait(self) -> None:
        pass

    def close(self) -> None:
        pass


class NormalsPipeline:
    """Normals of one topology for frame after frame of new positions.

    Parameters
    ----------
    topology : Topology (built once; its arrays are uploaded once), or a
        Grid (clnormals.grid: no arrays at all), whose frames are (H, W, 3)
        points, or (H, W) heights for a Grid with a spacing, and whose
        results are (H, W, 3)
    weighting : "area" (default), "angle", "uniform" or "max"
    crease_angle : None (default: smooth vertex normals, (V, 3) per frame)
        or degrees in [0, 180] (corner normals, (F, 3, 3) per frame)
    rule : "cone" or "fan", with crease_angle
    method : vertex normals of a Topology on OpenCL only, as for
        ``vertex_normals``: "auto" (default: "ring" or "clusters", as the
        one-call API chooses for the Topology), "clusters" (the Topology's
        cluster layout, built at the first frame), "ring", "fused" or
        "gather" (per-vertex layouts that need no build from positions);
        every other pipeline takes "auto".  Each method gives the bits of
        the one-call API with the same method
    queue : pyopencl.CommandQueue, optional (default device otherwise); an
        in-order queue, which the pipeline uses for all its work
    backend : "opencl" (default) or "numpy" (the float64 specification,
        each frame computed when submitted; ``out="device"`` and device
        frames need OpenCL)

    Use ``submit`` / ``compute`` for single frames, ``map`` for a stream;
    ``close()`` (or a ``with`` block) waits for the work in flight and
    releases the buffers.  A pipeline may be shared by threads: each
    ``submit`` (and so each frame of every ``map``) takes the pipeline's lock
    while it enqueues, so every frame gets its own result, bit for bit the
    one it gets alone; frames from several threads simply take turns.
    """

    def __init__(
        self,
        topology: Topology | Grid,
        *,
        weighting: str = "area",
        crease_angle: float | None = None,
        rule: str = "cone",
        method: str = "auto",
        queue=None,
        backend: str = "opencl",
    ):
        if not isinstance(topology, (Topology, Grid)):
            raise TypeError(f"topology must be a clnormals.Topology or Grid; found {type(topology).__name__}")
        self.topology = topology
        is_grid = isinstance(topology, Grid)
        if is_grid and crease_angle is not None:
            raise ValueError("a Grid has smooth vertex normals only: crease_angle must be None")
        self.weighting = validate.weighting(weighting)
        self.rule = validate.rule(rule)
        self.crease_angle = None if crease_angle is None else validate.crease_angle(crease_angle)
        self.backend = validate.backend(backend)
        self.method = _pipeline_method(validate.method(method), is_grid or self.crease_angle is not None)
        if is_grid:
            self.frame_shape, self.shape = topology.frame_shape, (*topology.shape, 3)
        else:
            self.frame_shape = (topology.n_vertices, 3)
            self.shape = (topology.n_vertices, 3) if self.crease_angle is None else (topology.n_faces, 3, 3)
        options = {"weighting": self.weighting, "crease_angle": self.crease_angle, "rule": self.rule}
        if self.backend == "numpy":
            self._frames = _Immediate(topology, self.frame_shape, self.shape, **options)
            self.queue = None
            self.method = "clusters" if self.method == "auto" else self.method  # no methods here
        else:
            from .backends.opencl.pipeline import Frames

            self._frames = Frames(topology, self.frame_shape, self.shape, queue=queue, method=self.method, **options)
            self.queue = self._frames.queue
            self.method = self._frames.method
        self._closed = False
        self._lock = threading.Lock()  # one frame enqueued at a time: the slots are used in turn
        # build the programs and upload the topology now, not in the first frame (a frame of zeros
        # builds no cluster layout: that comes from the first frame submitted)
        if topology.n_vertices and self.backend == "opencl":
            self.compute(np.zeros(self.frame_shape, np.float32))

    # -- frames ------------------------------------------------------------------------

    def submit(self, vertices, *, out: str | np.ndarray = "host", copy: bool = True) -> PendingNormals:
        """Enqueue one frame; return at once with its PendingNormals.

        Parameters
        ----------
        vertices : (V, 3) float32 or float64 numpy array, or a (V, 3) float32
            C-contiguous ``pyopencl.array.Array`` on this queue's context
            (copied on the device, after its events)
        out : "host" (default: a new numpy array per frame), "device" (a new
            ``pyopencl.array.Array``), or a float32 C-contiguous numpy array
            of the result's shape to write into (it must not be read before
            ``result()`` returns; with ``copy=False`` not the frame's own memory)
        copy : True (default): a numpy frame is copied before this returns,
            so the caller may change it at once.  False: the kernels read the
            caller's array itself (on a device that shares host memory, PoCL)
            or upload straight from it, saving one pass over the positions;
            the caller must not change it until this frame's ``result()``
            returns.  As in numpy 2, ``copy=False`` raises ValueError if the
            frame is not float32 C-contiguous (a copy would be needed).

        A frame of the wrong shape, dtype or kind, non-finite positions and
        a bad ``out`` raise before anything is enqueued.
        """
        target = self._output(out, reads=() if copy else (vertices,))
        with self._lock:
            if self._closed:
                raise RuntimeError("this NormalsPipeline is closed")
            return PendingNormals(*self._frames.submit(vertices, target, copy))

    def compute(self, vertices, *, out: str | np.ndarray = "host", copy: bool = True):
        """``submit(vertices, out=out, copy=copy).result()``."""
        return self.submit(vertices, out=out, copy=copy).result()

    def map(self, frames: Iterable, *, out: str = "host", copy: bool = True) -> Iterator:
        """Normals of each frame of ``frames``, in order.

        Frame k + 1 is taken from ``frames`` (so the caller's code producing
        it runs) and enqueued while frame k computes; frame k's result is
        then handed back.  If the iteration stops early or raises, the
        frames in flight are finished and the pipeline stays usable.

        ``copy=False`` (see ``submit``) is for iterables that yield a new
        array per frame: producing frame k + 1 must not change frame k's
        array in place, since frame k is still being computed then.
        """
        pending: collections.deque[PendingNormals] = collections.deque()
        try:
            for frame in frames:
                pending.append(self.submit(frame, out=out, copy=copy))
                if len(pending) > 1:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for waiting in pending:
                if waiting.event is not None:
                    waiting.event.wait()

    # -- lifetime ---------------------------------------------------------------------------

    def close(self) -> None:
        """Wait for every frame in flight, then release the buffers.  Pending
        results stay available; further submits raise."""
        with self._lock:
            if self._closed:
                return
            self._frames.close()
            self._closed = True

    def __del__(self) -> None:
        # a pipeline dropped without close(): its frames in flight still use
        # the slots' memory, so wait for them before that memory goes
        try:
            frames = getattr(self, "_frames", None)
            if frames is not None and not self._closed:
                frames.wait()
        except Exception:  # interpreter shutdown: the OpenCL runtime may be gone
            pass

    def __enter__(self) -> NormalsPipeline:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        kind = "vertex" if self.crease_angle is None else f"corner, {self.crease_angle} deg, {self.rule}"
        state = ", closed" if self._closed else ""
        backend = "" if self.backend == "opencl" else f", backend={self.backend!r}"
        method = "" if self.method == "clusters" else f", method={self.method!r}"
        return f"NormalsPipeline({self.topology!r}, {kind}, {self.weighting}{method}{backend}{state})"

    def _output(self, out, reads=()):
        if isinstance(out, np.ndarray):
            return validate.output(out, self.shape, reads=reads)
        if not isinstance(out, str) or out not in validate.OUTPUTS:
            raise ValueError(f"out must be one of {validate.OUTPUTS} or a numpy array; found {out!r}")
        if out == "device" and self.backend == "numpy":
            raise ValueError('out="device" needs backend="opencl"')
        return out


def _pipeline_method(method: str, fixed: bool) -> str:
    """The method a pipeline runs: "auto" for the OpenCL frames to resolve
    as the one-call API does once its layouts are built ("ring" or
    "clusters"; backends.opencl.pipeline.Frames), or "clusters" where
    nothing is chosen (a grid's or corner normals' kernels have no choice);
    ValueError for one it cannot run (the stream method reads raw faces,
    not a Topology)."""
    if method == "auto":
        return "clusters" if fixed else "auto"
    if fixed:
        raise ValueError(f"method applies to the vertex normals of a Topology only; found {method!r}")
    if method == "stream":
        raise ValueError(
            "a pipeline runs on a Topology's layout: method must be 'auto', 'clusters', 'ring', 'fused' or 'gather'"
        )
    return method


def _batch(frames, topology, queue, backend, out, **options) -> np.ndarray:
    frames = np.asarray(frames)
    with NormalsPipeline(topology, queue=queue, backend=backend, **options) as pipe:
        if frames.shape[1:] != pipe.frame_shape or frames.ndim < 2:
            raise ValueError(
                f"frames must have shape (T, V, 3) (for a Grid (T, H, W, 3), or (T, H, W) heights): "
                f"here (T, {', '.join(map(str, pipe.frame_shape))}); found {frames.shape}"
            )
        result = validate.output_or_new(out, (frames.shape[0], *pipe.shape))
        pending = collections.deque()
        # the frames stay untouched for the whole call: no staging copy is needed
        in_place = frames.dtype == np.float32 and frames.flags.c_contiguous
        for index, frame in enumerate(frames):
            pending.append(pipe.submit(frame, out=result[index], copy=not in_place))
            if len(pending) > 1:
                pending.popleft().result()
        for waiting in pending:
            waiting.result()
    return result


def vertex_normals_batch(
    frames, topology: Topology | Grid, *, weighting: str = "area", queue=None, backend: str = "opencl", out=None
) -> np.ndarray:
    """Smooth vertex normals of many frames of one topology (animation
    caches, datasets).

    Parameters
    ----------
    frames : (T, V, 3) float32 or float64 array; for a Grid (T, H, W, 3)
        points, or (T, H, W) heights for a Grid with a spacing
    topology : Topology of V vertices, or a Grid
    weighting, queue, backend : as for NormalsPipeline
    out : (T, V, 3) ((T, H, W, 3) for a Grid) float32 C-contiguous array to
        write into, optional

    Returns
    -------
    (T, V, 3) float32 ((T, H, W, 3) for a Grid).  Each frame runs the
    cluster kernels (the layout built at the first frame) or the grid
    kernels, double-buffered and written straight into the result.
    """
    return _batch(frames, topology, queue, backend, out, weighting=weighting)


def corner_normals_batch(
    frames,
    topology: Topology,
    *,
    crease_angle: float = 30.0,
    weighting: str = "area",
    rule: str = "cone",
    queue=None,
    backend: str = "opencl",
    out=None,
) -> np.ndarray:
    """Crease-aware corner normals of many frames of one topology.

    Parameters
    ----------
    frames : (T, V, 3) float32 or float64 array
    topology : Topology of V vertices and F faces
    crease_angle, weighting, rule, queue, backend : as for corner_normals
    out : (T, F, 3, 3) float32 C-contiguous array to write into, optional

    Returns
    -------
    (T, F, 3, 3) float32; each frame is one pass of the corner kernels (3 or
    4 launches), double-buffered, written straight into the result.
    """
    return _batch(
        frames,
        topology,
        queue,
        backend,
        out,
        crease_angle=validate.crease_angle(crease_angle),
        weighting=weighting,
        rule=rule,
    )
