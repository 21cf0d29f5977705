"""Normals for USD meshes, at every time sample of their points.

``import clnormals.usd`` needs the optional extra ``clnormals[usd]``
(``usd-core``, Pixar's USD); ``import clnormals`` never does.

For each ``UsdGeom.Mesh``: its polygons are triangulated once (fans), one
Topology is built, and every ``points`` time sample streams through one
``NormalsPipeline`` (double-buffered); ``normals`` are authored at the same
time codes, interpolation ``vertex`` for smooth normals, ``faceVarying`` for
crease-aware ones (a polygon corner gets the normalized sum of its
triangles' corner normals).  Normals are in the prim's own space (points are
never transformed), so transformed and instanced prims need nothing more.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from . import validate
from .pipeline import NormalsPipeline
from .topology import Topology

__all__ = ["PrimReport", "UsdReport", "add_normals", "triangulate"]

WRITABLE = (".usd", ".usda", ".usdc")
READABLE = (*WRITABLE, ".usdz")


class UsdError(ValueError):
    """A USD file or stage that cannot be read or written: one line, naming it."""


@dataclass
class PrimReport:
    """One mesh prim: what was authored (``samples`` > 0) or why not (``note``)."""

    path: str
    samples: int = 0
    vertices: int = 0
    faces: int = 0
    interpolation: str = ""
    note: str = ""


@dataclass
class UsdReport:
    """What ``add_normals`` did: a PrimReport per mesh, the frames computed,
    the seconds they took (reading points, normals, authoring) and the device."""

    prims: list[PrimReport] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0
    device: str = ""

    def lines(self) -> list[str]:
        done = [p for p in self.prims if p.samples]
        per_frame = f", {1e3 * self.seconds / self.frames:.1f} ms per frame" if self.frames else ""
        lines = [
            f"{len(done)} of {len(self.prims)} meshes, {self.frames} frames "
            f"({sum(p.vertices * p.samples for p in done):,} vertex-frames){per_frame} on {self.device}"
        ]
        lines += [
            f"  {p.path}: {p.samples} samples, {p.vertices:,} vertices, {p.faces:,} faces, {p.interpolation}"
            for p in done
        ]
        lines += [f"  {p.path}: skipped: {p.note}" for p in self.prims if not p.samples]
        return lines


def triangulate(counts: np.ndarray, indices: np.ndarray, left_handed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Fan triangles of USD polygons.

    Parameters
    ----------
    counts : (P,) faceVertexCounts (each >= 3; smaller polygons give no triangle)
    indices : (sum counts,) faceVertexIndices
    left_handed : orientation "leftHanded": the winding is reversed, so that
        the normals are those USD means

    Returns
    -------
    faces : (T, 3) int64 vertex indices, counter-clockwise
    corners : (T, 3) int64, the face-vertex position (into ``indices``) of
        each triangle corner
    """
    counts = np.asarray(counts, np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, np.int64)
    fans = np.maximum(counts - 2, 0)
    polygon = np.repeat(np.arange(len(counts)), fans)
    k = np.arange(fans.sum()) - np.repeat(np.cumsum(fans) - fans, fans)  # triangle k of its polygon
    first = starts[polygon]
    corners = np.column_stack([first, first + k + 1, first + k + 2])
    if left_handed:
        corners = corners[:, [0, 2, 1]]
    return np.asarray(indices, np.int64)[corners], corners


def add_normals(
    stage_or_path,
    output=None,
    *,
    weighting: str = "area",
    crease_angle: float | None = None,
    rule: str = "cone",
    prims=None,
    time_range: tuple[float, float] | None = None,
    subdivided: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    queue=None,
) -> UsdReport:
    """Author normals on the meshes of a USD stage, at every time sample.

    Parameters
    ----------
    stage_or_path : a ``Usd.Stage`` (normals go to its current edit target),
        or a .usd/.usda/.usdc/.usdz file
    output : for a file: where the result goes (.usd, .usda or .usdc), a copy
        of the input's root layer with the normals; None writes into the
        input itself, only with ``overwrite=True``
    weighting, rule : as for ``clnormals.vertex_normals`` / ``corner_normals``
    crease_angle : None: smooth normals, interpolation "vertex"; degrees:
        crease-aware ones, interpolation "faceVarying"
    prims : prim paths to treat (default: every Mesh on the stage)
    time_range : (first, last) time codes, inclusive; default all samples
    subdivided : also treat meshes whose subdivisionScheme is not "none"
        (a subdivision surface normally carries no authored normals)
    progress : a tqdm bar over the time samples (stderr)
    queue : pyopencl.CommandQueue, optional

    Returns
    -------
    UsdReport.  A mesh whose topology changes between samples, or with a
    time-sampled topology, is refused with a note (its normals would need a
    Topology per change); so are instance proxies (author their prototype
    where it is defined) and meshes without points.
    """
    weighting = validate.weighting(weighting)
    rule = validate.rule(rule)
    if crease_angle is not None:
        crease_angle = validate.crease_angle(crease_angle)
    stage, save_as = _open(stage_or_path, output, overwrite)
    report = UsdReport()
    start = time.perf_counter()
    for mesh in _meshes(stage, prims):
        report.prims.append(
            _mesh_normals(mesh, weighting, crease_angle, rule, time_range, subdivided, progress, queue, report)
        )
    report.seconds = time.perf_counter() - start
    report.device = _device_name(queue)
    if save_as is not None:
        try:
            saved = stage.GetRootLayer().Save()
        except Exception as error:
            raise UsdError(f"{save_as}: cannot be written: {error}") from None
        if not saved:
            raise UsdError(f"{save_as}: cannot be written (USD refused to save the layer)")
    return report


def _open(stage_or_path, output, overwrite: bool):
    """(stage to author into, path it is saved to or None)."""
    if isinstance(stage_or_path, Usd.Stage):
        return stage_or_path, None
    source = Path(stage_or_path)
    if source.suffix.lower() not in READABLE:
        raise UsdError(f"{source}: not a USD file; readable: {', '.join(READABLE)}")
    if not source.is_file():
        raise UsdError(f"{source}: no such file")
    target = source if output is None else Path(output)
    if target.suffix.lower() not in WRITABLE:
        raise UsdError(f"{target}: cannot write {target.suffix or '(no suffix)'!r}; write one of {', '.join(WRITABLE)}")
    if target.resolve() == source.resolve() and not overwrite:
        raise UsdError(f"{source}: refusing to overwrite the input (pass overwrite=True / --overwrite)")
    layer = Sdf.Layer.FindOrOpen(str(source))
    if layer is None:
        raise UsdError(f"{source}: cannot be read as USD")
    if target.resolve() != source.resolve():
        target.parent.mkdir(parents=True, exist_ok=True)
        if not layer.Export(str(target)):
            raise UsdError(f"{target}: cannot be written")
    stage = Usd.Stage.Open(str(target))
    if stage is None:
        raise UsdError(f"{target}: cannot be opened as a stage")
    return stage, target


def _meshes(stage: Usd.Stage, prims):
    if prims is None:
        return [UsdGeom.Mesh(prim) for prim in stage.Traverse() if prim.IsA(UsdGeom.Mesh)]
    found = []
    for path in prims:
        prim = stage.GetPrimAtPath(str(path))
        if not prim or not prim.IsA(UsdGeom.Mesh):
            raise UsdError(f"{path}: no Mesh prim at this path")
        found.append(UsdGeom.Mesh(prim))
    return found


def _mesh_normals(mesh, weighting, crease_angle, rule, time_range, subdivided, progress, queue, report) -> PrimReport:
    prim = mesh.GetPrim()
    entry = PrimReport(str(prim.GetPath()))
    if prim.IsInstanceProxy():
        entry.note = "an instance proxy: author its prototype where it is defined"
        return entry
    scheme = mesh.GetSubdivisionSchemeAttr().Get()
    if scheme != UsdGeom.Tokens.none and not subdivided:
        entry.note = f'subdivisionScheme "{scheme}": a subdivision surface carries no authored normals (--subdivided)'
        return entry
    counts_attr, indices_attr = mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()
    if counts_attr.GetNumTimeSamples() > 1 or indices_attr.GetNumTimeSamples() > 1:
        first = (counts_attr.Get(Usd.TimeCode.EarliestTime()), indices_attr.Get(Usd.TimeCode.EarliestTime()))
        for t in sorted(set(counts_attr.GetTimeSamples()) | set(indices_attr.GetTimeSamples())):
            if (counts_attr.Get(t), indices_attr.Get(t)) != first:
                entry.note = f"its topology changes at time {t:g}: refused (one Topology per change is not supported)"
                return entry
    counts = np.asarray(counts_attr.Get(Usd.TimeCode.EarliestTime()) or [], np.int64)
    indices = np.asarray(indices_attr.Get(Usd.TimeCode.EarliestTime()) or [], np.int64)
    points_attr = mesh.GetPointsAttr()
    times = points_attr.GetTimeSamples()
    if time_range is not None:
        times = [t for t in times if time_range[0] <= t <= time_range[1]]
    codes = [Usd.TimeCode(t) for t in times] or (
        [Usd.TimeCode.Default()] if not points_attr.GetNumTimeSamples() else []
    )
    first_points = points_attr.Get(codes[0]) if codes else None
    if first_points is None or not len(first_points):
        entry.note = "no points" if codes else "no time samples in the range"
        return entry
    if counts.sum() != len(indices) or (len(indices) and (indices.min() < 0 or indices.max() >= len(first_points))):
        entry.note = "faceVertexCounts and faceVertexIndices disagree with the points"
        return entry
    orientation = mesh.GetOrientationAttr().Get()
    faces, corners = triangulate(counts, indices, orientation == UsdGeom.Tokens.leftHanded)
    topology = Topology(faces, len(first_points))
    normals_attr = mesh.GetNormalsAttr()
    if crease_angle is None:
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    else:
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("normals")
    if primvar and primvar.HasAuthoredValue():
        primvar.GetAttr().Block()  # primvars:normals would take precedence over the normals written here
    frames = (np.asarray(points_attr.Get(code), np.float32) for code in codes)
    if progress:
        import sys

        from tqdm import tqdm

        frames = tqdm(frames, total=len(codes), unit="frame", file=sys.stderr, desc=entry.path)
    with NormalsPipeline(topology, weighting=weighting, crease_angle=crease_angle, rule=rule, queue=queue) as pipe:
        for code, normals in zip(codes, pipe.map(frames), strict=True):
            if crease_angle is not None:
                normals = _polygon_corner_normals(normals, corners, len(indices))
            normals_attr.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(normals, np.float32)), code)
    entry.samples, entry.vertices, entry.faces = len(codes), len(first_points), len(counts)
    entry.interpolation = "vertex" if crease_angle is None else "faceVarying"
    report.frames += len(codes)
    return entry


def _polygon_corner_normals(triangle_normals: np.ndarray, corners: np.ndarray, n_corners: int) -> np.ndarray:
    """(n_corners, 3) float32: each polygon corner's normalized sum of the
    normals its triangles give it (one triangle for most corners)."""
    sums = np.zeros((n_corners, 3), np.float64)
    np.add.at(sums, corners.ravel(), triangle_normals.reshape(-1, 3).astype(np.float64))
    lengths = np.linalg.norm(sums, axis=1, keepdims=True)
    return np.divide(sums, lengths, out=np.zeros_like(sums), where=lengths > 0).astype(np.float32)


def _device_name(queue) -> str:
    from .backends.opencl import default_queue

    return (queue or default_queue()).device.name.strip()
