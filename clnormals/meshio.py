"""Mesh files in and out, through trimesh: what the command line reads
(OBJ, PLY, STL, OFF, GLB/GLTF) and writes (OBJ ``vn``, PLY ``nx ny nz``,
glTF ``NORMAL``)."""

from __future__ import annotations

import os
import re
import tempfile
import warnings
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


def describe(error: BaseException) -> str:
    """One line for any exception: its message's first line, or its type's
    name when the message is empty."""
    if isinstance(error, OSError) and error.strerror:  # "Permission denied: out/x.obj", not "[Errno 13] ..."
        return error.strerror + (f": {error.filename}" if error.filename else "")
    lines = str(error).strip().splitlines()
    return lines[0][:300] if lines else type(error).__name__


def load(path) -> LoadedMesh:
    """Read a triangle mesh (a scene's meshes are joined, with their
    transforms applied).  Raises MeshFileError naming the file and the
    problem: missing, unknown format, unreadable, truncated, no triangles.

    An OBJ keeps every vertex in file order, unreferenced ones included
    (they get zero normals), so that written vertex i is read vertex i;
    only an OBJ whose materials split it into several meshes is read as
    trimesh reads it by default (each mesh's referenced vertices)."""
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in READABLE:
        raise MeshFileError(f"{path}: unknown format {suffix or '(no suffix)'!r}; readable: {', '.join(READABLE)}")
    if not path.is_file():
        raise MeshFileError(f"{path}: no such file")
    if suffix == ".stl":
        _check_binary_stl(path)
    try:
        with warnings.catch_warnings():  # readers warn about what they then handle (NaN medians, ...)
            warnings.simplefilter("ignore")
            loaded = trimesh.load(path, process=False, **({"maintain_order": True} if suffix == ".obj" else {}))
            if suffix == ".obj" and isinstance(loaded, trimesh.Scene) and len(loaded.geometry) > 1:
                loaded = trimesh.load(path, process=False)  # every mesh would carry every vertex
    except Exception as error:  # trimesh raises many kinds for a corrupt file
        raise MeshFileError(f"{path}: cannot be read as {suffix[1:].upper()}: {describe(error)[:200]}") from None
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
    # only STL is a soup by format: an indexed file whose faces happen to
    # use each vertex once keeps its vertices (and their order)
    return LoadedMesh(vertices, faces, suffix == ".stl", notes)


def _check_binary_stl(path: Path) -> None:
    """MeshFileError for a binary STL whose size disagrees with its triangle
    count (84 + 50 n bytes); an ASCII STL is left to the reader."""
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(1024)
    if head[:5].lower() == b"solid" and b"facet" in head.lower():
        return  # ASCII (a binary header may start with "solid" too, but has no "facet" text after it)
    if size < 84:
        raise MeshFileError(f"{path}: truncated: {size} of at least 84 bytes of a binary STL header")
    count = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * count
    if size < expected:
        raise MeshFileError(f"{path}: truncated: {size} of {expected} bytes (its header counts {count:,} triangles)")
    if size > expected:
        raise MeshFileError(
            f"{path}: {size} bytes, but its header counts {count:,} triangles ({expected} bytes): "
            "not a valid binary STL"
        )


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
    (or an interrupt) leaves nothing behind.  OBJ and PLY keep float64
    positions exactly (OBJ to 17 significant digits, PLY as doubles: a mesh at any
    scale or offset survives), normals exactly.  glTF stores float32
    positions: a mesh far from the origin, or beyond float32's range, is
    written centred and scaled under a node transform that undoes it; glTF
    also requires unit normals, so zero rows (isolated vertices, degenerate
    faces only) are written as +z there.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITABLE:
        raise MeshFileError(
            f"{path}: cannot store vertex normals in {suffix or '(no suffix)'!r}; use one of {', '.join(WRITABLE)}"
        )
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    normals = np.asarray(normals, np.float32)
    writers = {".obj": _write_obj, ".ply": _write_ply, ".glb": _write_gltf, ".gltf": _write_gltf}
    _write_atomically(path, lambda temporary: writers[suffix](temporary, vertices, faces, normals, suffix))


def save_image(image, path) -> None:
    """Save a PIL image like ``save`` (a temporary file renamed into place,
    the usual permission bits); MeshFileError (one line) on failure."""
    path = Path(path)
    _write_atomically(path, lambda temporary: image.save(temporary, format=_image_format(path)))


def _write_atomically(path: Path, write) -> None:
    """``write(temporary)`` a file beside ``path``, give it the mode a new
    file (or the file it replaces) would have, and rename it into place.
    MeshFileError on any failure; the temporary file never stays behind."""
    temporary = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        mode = _mode_for(path)
        handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
        os.close(handle)
        write(temporary)
        os.chmod(temporary, mode)  # mkstemp makes it 0600
        os.replace(temporary, path)
        temporary = None
    except Exception as error:
        raise MeshFileError(f"{path}: cannot be written: {describe(error)}") from None
    finally:  # also on KeyboardInterrupt and the command's SIGTERM
        if temporary is not None:
            Path(temporary).unlink(missing_ok=True)


_ROWS_PER_CHUNK = 65536


def _write_rows(handle, row_format: str, values: np.ndarray) -> None:
    """``row_format % row`` for every row, formatted a chunk at a time (one
    string format per chunk: ~10x faster here than np.savetxt)."""
    for start in range(0, len(values), _ROWS_PER_CHUNK):
        chunk = values[start : start + _ROWS_PER_CHUNK]
        handle.write((row_format * len(chunk)) % tuple(chunk.ravel().tolist()))


def _write_obj(temporary, vertices, faces, normals, _suffix) -> None:
    with open(temporary, "w", encoding="ascii", newline="\n") as handle:
        handle.write("# clnormals: v float64, vn float32, both exact\n")
        _write_rows(handle, "v %.17g %.17g %.17g\n", vertices)
        _write_rows(handle, "vn %.9g %.9g %.9g\n", normals)
        corners = faces + 1
        _write_rows(handle, "f %d//%d %d//%d %d//%d\n", np.repeat(corners, 2, axis=1))


def _write_ply(temporary, vertices, faces, normals, _suffix) -> None:
    rows = np.empty(len(vertices), [(n, "<f8") for n in "xyz"] + [(n, "<f4") for n in ("nx", "ny", "nz")])
    for k, name in enumerate("xyz"):
        rows[name] = vertices[:, k]
    for k, name in enumerate(("nx", "ny", "nz")):
        rows[name] = normals[:, k]
    triangles = np.empty(len(faces), [("n", "u1"), ("corners", "<i4", (3,))])
    triangles["n"] = 3
    triangles["corners"] = faces
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by clnormals\n"
        f"element vertex {len(vertices)}\n"
        "property double x\nproperty double y\nproperty double z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with open(temporary, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(rows.tobytes())
        handle.write(triangles.tobytes())


def _write_gltf(temporary, vertices, faces, normals, suffix) -> None:
    import trimesh

    from .validate import row_locator, safe_frame

    # glTF positions are float32: they are written in the frame the kernels
    # use (centred, scaled by a power of two), under a node transform, a
    # float64 JSON matrix, that puts them back
    vertices, center, exponent = safe_frame(vertices, "vertices", row_locator(vertices), columns=3)
    transform = np.diag([*[float(np.ldexp(1.0, -exponent))] * 3, 1.0])
    if center is not None:
        transform[:3, 3] = center
    normals = normals.copy()
    normals[~np.any(normals != 0, axis=1)] = (0.0, 0.0, 1.0)
    mesh = trimesh.Trimesh(vertices, faces, vertex_normals=normals, process=False)
    scene = trimesh.Scene()
    scene.add_geometry(mesh, transform=None if center is None and not exponent else transform)
    # trimesh's scene bounds (not written) may overflow under a huge node scale
    with np.errstate(over="ignore", invalid="ignore"):
        if suffix == ".gltf":  # a .gltf names its buffers by file: write the embedded form
            data = trimesh.exchange.gltf.export_gltf(scene, include_normals=True, embed_buffers=True)
            Path(temporary).write_bytes(data["model.gltf"])
        else:
            Path(temporary).write_bytes(trimesh.exchange.gltf.export_glb(scene, include_normals=True))


def _image_format(path: Path) -> str:
    from PIL import Image

    Image.init()
    name = Image.EXTENSION.get(path.suffix.lower())
    if name is None:
        raise MeshFileError(f"{path}: unknown image format {path.suffix or '(no suffix)'!r}; use .png")
    return name


def _mode_for(path: Path) -> int:
    """The permission bits a written file gets: an existing file's own, else
    0o666 less the process's umask (what open() would give it)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask sets as it reads, racing other threads)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
