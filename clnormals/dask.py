"""Normals past one machine, on Dask: arrays of frames and batches of files.

``import clnormals.dask`` needs the optional extra ``clnormals[dask]``
(``dask[array]``, ``distributed``); ``import clnormals`` never does.

Frames: a dask array ``(T, V, 3)`` (a Zarr store through
``dask.array.from_zarr``, for instance) chunked along T becomes a lazy dask
array of normals with the same T chunks.  Each chunk runs through one
``NormalsPipeline`` of the worker process (double-buffered, written straight
into the chunk's result), not one call per frame from Python.  The topology
is one key of the graph: each worker receives it once, and keeps one
pipeline per (topology, options), so its arrays are uploaded once per worker
process, whatever the number of chunks and computations (topologies are
known by content, ``Topology.token``).  OpenCL contexts and programs are
built lazily, once per process, as everywhere in clnormals.

Files: ``convert_files`` runs the command's conversion of each file as a
task (one file, one task) on a ``distributed`` cluster, and reports every
file; a bad file is reported, never raised out of the batch.
"""

from __future__ import annotations

import collections
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import dask
import dask.array as da
import numpy as np

from . import validate
from .grid import Grid
from .topology import Topology

__all__ = [
    "FileReport",
    "convert_files",
    "corner_normals",
    "grid_normals",
    "vertex_normals",
    "worker_counts",
]


class RechunkWarning(UserWarning):
    """Frames chunked along a vertex axis were rechunked to whole frames."""


# -- frames --------------------------------------------------------------------------


def vertex_normals(frames, topology: Topology, *, weighting: str = "area", backend: str = "opencl"):
    """Smooth vertex normals of every frame, lazily.

    Parameters
    ----------
    frames : dask array (T, V, 3) of float32 or float64, chunked along T (a
        chunked V axis is rechunked to whole frames, with a RechunkWarning:
        a frame's normals need all of its vertices, so the alternative would
        be to refuse a common layout of frame stores)
    topology : Topology of V vertices (sent to each worker once)
    weighting, backend : as for ``clnormals.vertex_normals``

    Returns
    -------
    dask array (T, V, 3) float32 with the frames' T chunks; each frame equal,
    bit for bit, to ``NormalsPipeline(topology).compute(frame)``.
    """
    return _normals(frames, topology, (topology.n_vertices, 3), weighting=weighting, backend=backend)


def corner_normals(
    frames,
    topology: Topology,
    *,
    crease_angle: float = 30.0,
    weighting: str = "area",
    rule: str = "cone",
    backend: str = "opencl",
):
    """Crease-aware corner normals of every frame, lazily: a dask array
    (T, F, 3, 3) float32 with the frames' T chunks (see ``vertex_normals``
    for ``frames``; the options as for ``clnormals.corner_normals``)."""
    crease_angle = validate.crease_angle(crease_angle)
    options = {"weighting": weighting, "crease_angle": crease_angle, "rule": validate.rule(rule), "backend": backend}
    return _normals(frames, topology, (topology.n_faces, 3, 3), **options)


def grid_normals(frames, grid: Grid, *, weighting: str = "area", backend: str = "opencl"):
    """Normals of a deforming grid, lazily: frames (T, H, W, 3) of points,
    or (T, H, W) heights for a Grid with a spacing; returns (T, H, W, 3)
    float32 with the frames' T chunks."""
    if not isinstance(grid, Grid):
        raise TypeError(f"grid must be a clnormals.Grid; found {type(grid).__name__}")
    return _normals(frames, grid, (*grid.shape, 3), weighting=weighting, backend=backend)


def _normals(frames, topology, result_shape: tuple[int, ...], **options):
    if not isinstance(topology, (Topology, Grid)):
        raise TypeError(f"topology must be a clnormals.Topology; found {type(topology).__name__}")
    options["weighting"] = validate.weighting(options["weighting"])
    options["backend"] = validate.backend(options["backend"])
    options.setdefault("crease_angle", None)
    options.setdefault("rule", "cone")
    frame_shape = topology.frame_shape if isinstance(topology, Grid) else (topology.n_vertices, 3)
    frames = _whole_frames(frames, frame_shape)
    # one key for the topology (or grid), named by its content: each worker
    # fetches it once per computation, and uploads it once per process
    shared = dask.delayed(topology, pure=True)
    parts = [
        da.from_delayed(
            dask.delayed(_chunk_normals, pure=True)(block, shared, options),
            shape=(count, *result_shape),
            dtype=np.float32,
        )
        for block, count in zip(frames.to_delayed().ravel(), frames.chunks[0], strict=True)
    ]
    if not parts:
        return da.zeros((0, *result_shape), dtype=np.float32)
    return da.concatenate(parts, axis=0)


def _whole_frames(frames, frame_shape: tuple[int, ...]):
    """``frames`` as a dask array chunked along its first axis only."""
    if not isinstance(frames, da.Array):
        raise TypeError(f"frames must be a dask.array.Array; found {type(frames).__name__} (use dask.array.from_array)")
    if frames.dtype not in (np.float32, np.float64):
        raise TypeError(f"frames must have dtype float32 or float64; found {frames.dtype}")
    if frames.shape[1:] != tuple(frame_shape):
        expected = ", ".join(map(str, frame_shape))
        raise ValueError(f"frames must have shape (T, {expected}); found {frames.shape}")
    if any(len(chunks) > 1 for chunks in frames.chunks[1:]):
        warnings.warn(
            f"frames are chunked along a vertex axis ({frames.chunksize}): rechunked to whole frames, "
            "since a frame's normals need all of its vertices (store frames chunked along T only)",
            RechunkWarning,
            stacklevel=4,
        )
        frames = frames.rechunk({axis: -1 for axis in range(1, frames.ndim)})
    return frames


# -- what runs on a worker -------------------------------------------------------------


_lock = threading.Lock()
_KEPT_TOPOLOGIES = 4
"""Topologies whose pipelines (and device layouts) a worker keeps, least
recently used first out."""
_kept: collections.OrderedDict = collections.OrderedDict()  # key -> (topology, {options: NormalsPipeline})
_counts = {"topologies": 0, "pipelines": 0, "chunks": 0}


def _pipeline(topology, options: dict):
    """This process's pipeline for ``topology`` and ``options``, made once
    and shared by the process's threads (a NormalsPipeline may be: each
    submit enqueues under its lock).  Topologies are known by content
    (``Topology.token``), so a later computation with the same topology,
    shipped again in its graph, finds its arrays and cluster layout already
    on the device."""
    from .pipeline import NormalsPipeline

    key = topology.token if isinstance(topology, Topology) else topology
    options_key = tuple(sorted(options.items()))
    with _lock:
        if key not in _kept:
            _kept[key] = (topology, {})
            _counts["topologies"] += 1
            if len(_kept) > _KEPT_TOPOLOGIES:
                _, (_, evicted) = _kept.popitem(last=False)
                for old in evicted.values():
                    old.close()
        _kept.move_to_end(key)
        known, pipes = _kept[key]
        pipe = pipes.get(options_key)
        if pipe is None:
            pipe = pipes[options_key] = NormalsPipeline(known, **options)
            _counts["pipelines"] += 1
        _counts["chunks"] += 1
        return pipe


def _chunk_normals(block: np.ndarray, topology, options: dict) -> np.ndarray:
    """The normals of a chunk of frames (t, ...) through this process's
    pipeline: frame k + 1 uploads while frame k computes, each written
    straight into the chunk's result."""
    pipe = _pipeline(topology, options)
    result = np.empty((len(block), *pipe.shape), np.float32)
    pending = [pipe.submit(frame, out=result[index]) for index, frame in enumerate(block)]
    for waiting in pending:
        waiting.result()
    return result


def worker_counts() -> dict[str, int]:
    """In this process: how many distinct topologies were uploaded (each
    once, whatever the chunks and computations), pipelines made, and chunks
    computed.  For tests and reports: ``client.run(worker_counts)``."""
    with _lock:
        return dict(_counts)


# -- files -----------------------------------------------------------------------------


@dataclass
class FileReport:
    """What happened to one file of a batch: ``ok``, and the report's lines
    (as the command prints them) or the one-line error."""

    source: str
    target: str
    ok: bool
    lines: list[str] = field(default_factory=list)
    error: str = ""


def convert_files(
    paths, out_dir, *, client=None, progress: bool = True, device: int | None = None, **options
) -> list[FileReport]:
    """Convert mesh files as the command does, one Dask task per file.

    Parameters
    ----------
    paths : mesh files (see clnormals.meshio.READABLE)
    out_dir : folder for the results (NAME.EXT, the format kept when it
        can store normals, else OBJ)
    client : a ``distributed.Client``; None: the current client if there is
        one, else the files are converted here, one after the other
    progress : a tqdm bar over the completed files (on stderr)
    device : OpenCL device index of ``clnormals info`` on each worker, or None
    options : weighting, crease, rule, weld, backend (clnormals.convert.Options)

    Returns
    -------
    a FileReport per path, in the order given; a bad file is reported, never
    raised out of the batch (a worker lost while converting it is retried by
    Dask, then reported).
    """
    paths = [str(path) for path in paths]
    out_dir = Path(out_dir)
    targets = [str(_target(Path(path), out_dir)) for path in paths]
    if client is None:
        client = _current_client()
    if client is None:
        jobs = zip(paths, targets, strict=True)
        return [_convert_one(source, target, options, device) for source, target in _bar(jobs, len(paths), progress)]
    from distributed import as_completed

    futures = client.map(_convert_one, paths, targets, options=options, device=device, pure=False)
    order = {future.key: index for index, future in enumerate(futures)}
    reports: list[FileReport | None] = [None] * len(paths)
    try:
        for future in _bar(as_completed(futures), len(futures), progress):
            index = order[future.key]
            try:
                reports[index] = future.result()
            except Exception as error:  # the task itself failed (a worker lost too often): still a report
                from .convert import failure_line

                reports[index] = FileReport(
                    paths[index], targets[index], False, error=failure_line(paths[index], error)
                )
    except BaseException:
        client.cancel(futures)
        raise
    return reports


def _target(source: Path, out_dir: Path) -> Path:
    from . import meshio

    return out_dir / (source.stem + meshio.output_suffix(source))


def _convert_one(source: str, target: str, options: dict, device: int | None) -> FileReport:
    """One file (on a worker): never raises for a bad file."""
    from .convert import Options, convert, failure_line

    try:
        if Path(target).resolve() == Path(source).resolve():
            raise ValueError(f"{source}: refusing to overwrite the input")
        report = convert(source, target, Options(**options, queue=_device_queue(device)))
    except Exception as error:
        return FileReport(source, target, False, error=failure_line(source, error))
    return FileReport(source, target, True, lines=report.lines())


_queues: dict[int, object] = {}


def _device_queue(index: int | None):
    """A queue on device ``index`` of ``clnormals info``'s list, made once
    per process; None for the default device."""
    if index is None:
        return None
    with _lock:
        if index not in _queues:
            import pyopencl as cl

            from .backends import opencl

            devices = opencl.all_devices()
            if not 0 <= index < len(devices):
                raise ValueError(f"device {index}: this worker has {len(devices)} devices")
            _queues[index] = cl.CommandQueue(cl.Context([devices[index]]))
        return _queues[index]


def _current_client():
    try:
        from distributed import get_client

        return get_client()
    except (ImportError, ValueError):
        return None


def _bar(items, total: int, enabled: bool):
    if not enabled:
        return items
    import sys

    from tqdm import tqdm

    return tqdm(items, total=total, unit="file", file=sys.stderr)
