"""One mesh file in, the same mesh with normals out: what ``clnormals FILE``
does, as a function (``convert``) that returns its report."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import meshio
from .api import corner_normals, vertex_normals
from .diagnose import Diagnosis, diagnose
from .split import split_vertices
from .weld import weld


@dataclass
class Options:
    weighting: str = "area"
    crease: float | None = None  # degrees: corner normals, split for export
    rule: str = "cone"
    weld: float | None = None  # welding tolerance (fraction of the bbox diagonal); soups are always welded
    backend: str = "opencl"
    queue: object = None


@dataclass
class Report:
    source: Path
    target: Path
    diagnosis: Diagnosis
    notes: list[str]
    written_vertices: int
    normals_per_vertex: dict[str, int]  # how many vertices carry 1, 2, 3+ distinct normals
    seconds: float
    device: str

    def lines(self) -> list[str]:
        return [
            f"{self.source}: {self.diagnosis}",
            *[f"  note: {note}" for note in self.notes],
            f"  normals in {1e3 * self.seconds:.1f} ms on {self.device}; wrote {self.target} "
            f"({self.written_vertices:,} vertices)",
            "  distinct normals per vertex: "
            + ", ".join(f"{count:,} with {label}" for label, count in self.normals_per_vertex.items()),
        ]


def convert(source, target, options: Options) -> Report:
    """Read ``source``, compute its normals, write ``target`` (meshio.WRITABLE).

    Soups (STL: every triangle with its own corners) and ``options.weld`` are
    welded first (exactly, or within the tolerance).  With ``options.crease``
    the corner normals are computed and the mesh is split so that each
    vertex carries one (``split_vertices``); otherwise each vertex gets its
    smooth normal.  Raises MeshFileError (bad file, NaN coordinates, no
    triangles) before anything is written.
    """
    source, target = Path(source), Path(target)
    loaded = meshio.load(source)
    vertices, faces, notes = loaded.vertices, loaded.faces, list(loaded.notes)
    if not np.isfinite(vertices).all():
        row = int(np.argmax(~np.isfinite(vertices).all(axis=1)))
        raise meshio.MeshFileError(f"{source}: vertex {row} is not finite ({vertices[row].tolist()})")
    if loaded.soup or options.weld is not None:
        welded, index = weld(vertices, options.weld or 0.0)
        notes.append(f"welded {len(vertices):,} points to {len(welded):,} vertices")
        vertices, faces = welded.astype(np.float64), index[faces]
    try:
        diagnosis = diagnose(vertices, faces)
    except ValueError as error:  # out-of-range coordinates and the like
        raise meshio.MeshFileError(f"{source}: {error}") from None
    start = time.perf_counter()
    if options.crease is None:
        normals = vertex_normals(
            vertices, faces, weighting=options.weighting, backend=options.backend, queue=options.queue
        )
        out_vertices, out_faces, out_normals = vertices, faces, normals
        per_vertex = np.ones(len(vertices), np.int64)
    else:
        corners = corner_normals(
            vertices,
            faces,
            crease_angle=options.crease,
            weighting=options.weighting,
            rule=options.rule,
            backend=options.backend,
            queue=options.queue,
        )
        out_vertices, out_normals, out_faces, source_vertex = split_vertices(
            vertices.astype(np.float32), faces, corners
        )
        per_vertex = np.bincount(source_vertex, minlength=len(vertices))
    seconds = time.perf_counter() - start
    meshio.save(target, out_vertices, out_faces, out_normals)
    used = per_vertex[per_vertex > 0]
    histogram = {"1": int((used == 1).sum()), "2": int((used == 2).sum()), "3+": int((used >= 3).sum())}
    return Report(source, target, diagnosis, notes, len(out_vertices), histogram, seconds, _device_name(options))


def _device_name(options: Options) -> str:
    if options.backend == "numpy":
        return "numpy (float64 specification)"
    from .backends.opencl import default_queue

    queue = options.queue or default_queue()
    return queue.device.name.strip()


def failure_line(source, error: Exception) -> str:
    """One line naming the file and the problem.  A mesh file's own errors
    already name it; anything else is named by its type as well (a bug of
    ours, or of a reader, should be visible as one)."""
    message = meshio.describe(error)
    if not isinstance(error, (meshio.MeshFileError, ValueError, TypeError, OSError)):
        message = f"{type(error).__name__}: {message}"
    return message if message.startswith(str(source)) else f"{source}: {message}"
