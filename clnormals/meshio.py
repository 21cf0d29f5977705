"""Mesh files in and out, through trimesh: what the command line reads
(OBJ, PLY, STL, OFF, GLB/GLTF) and writes (OBJ ``vn``, PLY ``nx ny nz``,
glTF ``NORMAL``)."""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

READABLE = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
WRITABLE = (".obj", ".ply", ".glb", ".gltf")
"""Formats that can store vertex normals (STL stores face normals only,
OFF none)."""


class MeshFileError(ValueError):
    """A file that cannot be read or written as a mesh: the message names the
    file and the problem, in one line."""


@dataclass
class LoadedMesh:
    """vertices (V, 3) float64, faces (F, 3) int64, and what loading noticed."""

    vertices: np.ndarray
    faces: np.ndarray
    soup: bool  # every face has its own three vertices (STL): weld before computing
    notes: list[str] = field(default_factory=list)


def load(path) -> LoadedMesh:
    """Read a triangle mesh (a scene's meshes are joined, with their
    transforms applied).  Raises MeshFileError naming the file and the
    problem: missing, unknown format, unreadable, no triangles."""
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in READABLE:
        raise MeshFileError(f"{path}: unknown format {suffix or '(no suffix)'!r}; readable: {', '.join(READABLE)}")
    if not path.is_file():
        raise MeshFileError(f"{path}: no such file")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as error:  # trimesh raises many kinds for a corrupt file
        raise MeshFileError(
            f"{path}: cannot be read as {suffix[1:].upper()}: {str(error).splitlines()[0][:200]}"
        ) from None
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        loaded = trimesh.util.concatenate(meshes) if meshes else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshFileError(f"{path}: no triangles in the file")
    faces = np.asarray(loaded.faces, np.int64)
    vertices = np.asarray(loaded.vertices, np.float64)
    notes = []
    polygons = _polygons(path, suffix, len(faces))
    if polygons:
        notes.append(f"{polygons:,} faces with more than 3 sides were triangulated")
    soup = suffix == ".stl" or (
        len(vertices) == 3 * len(faces) and np.array_equal(faces.ravel(), np.arange(len(vertices)))
    )
    return LoadedMesh(vertices, faces, soup, notes)


_OBJ_POLYGON = re.compile(rb"\nf[ \t]+\S+[ \t]+\S+[ \t]+\S+[ \t]+[^\s#]")
"""A face line of four or more vertices, after a newline (a comment after
three does not count)."""


def _polygons(path: Path, suffix: str, n_triangles: int) -> int:
    """How many faces of a text OBJ or OFF file have more than 3 vertices
    (trimesh triangulates them silently into ``n_triangles`` in all)."""
    try:
        if suffix == ".obj":
            data = b"\n" + Path(path).read_bytes()
            # as many face lines as triangles: none had more sides (two byte
            # counts, ~3 ms for the bunny); else one scan for them (~40 ms)
            if data.count(b"\nf ") + data.count(b"\nf\t") == n_triangles:
                return 0
            return len(_OBJ_POLYGON.findall(data))
        if suffix == ".off":
            words = Path(path).read_text(encoding="utf-8", errors="replace").split()
            if not words or not words[0].endswith("OFF"):
                return 0
            n_vertices, n_faces = int(words[1]), int(words[2])
            position, count = 4 + 3 * n_vertices, 0
            for _ in range(n_faces):
                sides = int(words[position])
                count += sides > 3
                position += 1 + sides
            return count
    except (ValueError, IndexError, OSError):
        return 0
    return 0


def output_suffix(path) -> str:
    """The format a result of ``path`` is written in by default: its own if it
    can store normals, else OBJ."""
    suffix = Path(path).suffix.lower()
    return suffix if suffix in WRITABLE else ".obj"


def save(path, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
    """Write a mesh with per-vertex normals (unit length in float32).

    Written to a temporary file beside ``path`` and renamed, so a failure
    leaves nothing behind.  glTF requires unit normals: rows that are zero
    (isolated vertices, degenerate faces only) are written as +z there.
    """
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITABLE:
        raise MeshFileError(
            f"{path}: cannot store vertex normals in {suffix or '(no suffix)'!r}; use one of {', '.join(WRITABLE)}"
        )
    normals = np.asarray(normals, np.float32)
    if suffix in (".glb", ".gltf"):
        zero = ~np.any(normals != 0, axis=1)
        normals = normals.copy()
        normals[zero] = (0.0, 0.0, 1.0)
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), vertex_normals=normals, process=False)
    options = {".ply": {"vertex_normal": True}}.get(suffix, {"include_normals": True})
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
    os.close(handle)
    try:
        if suffix == ".gltf":  # a .gltf names its buffers by file: write the embedded form
            data = trimesh.exchange.gltf.export_gltf(mesh.scene(), include_normals=True, embed_buffers=True)
            Path(temporary).write_bytes(data["model.gltf"])
        else:
            mesh.export(temporary, file_type=suffix[1:], **options)
        os.replace(temporary, path)
    except Exception as error:
        Path(temporary).unlink(missing_ok=True)
        raise MeshFileError(f"{path}: cannot be written: {error}") from None
