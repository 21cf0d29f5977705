"""A hostile corpus for the command: bad bytes, lying headers, truncation,
encodings, path tricks, unwritable outputs, a full disk, signals and a
closed pipe.  Every case gives one line naming the file and the problem (no
traceback), the documented exit code, nothing written and no temporary file
left behind; a batch reports the file and goes on."""

from __future__ import annotations

import gc
import json
import os
import resource
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

import clnormals
from clnormals import cli, meshio

from .test_cli import read_obj

HERE = Path(__file__).resolve().parent


def stl_bytes() -> bytes:
    return trimesh.exchange.stl.export_stl(trimesh.creation.icosphere(2))


def glb_with(change) -> bytes:
    """A box's GLB with its JSON chunk changed by ``change(json)``."""
    glb = bytearray(trimesh.exchange.gltf.export_glb(trimesh.creation.box().scene()))
    length = struct.unpack("<I", glb[12:16])[0]
    document = json.loads(glb[20 : 20 + length])
    change(document)
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    out = glb[:12] + struct.pack("<I", len(text)) + b"JSON" + text + glb[20 + length :]
    out[8:12] = struct.pack("<I", len(out))
    return bytes(out)


def set_path(document, *keys_and_value):
    *keys, value = keys_and_value
    node = document
    for key in keys[:-1]:
        node = node[key]
    node[keys[-1]] = value


TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"

BAD_FILES = {
    # name: (file name, bytes, what the one line must say)
    "missing": ("missing.obj", None, "no such file"),
    "unknown suffix": ("mesh.xyz", b"v 0 0 0\n", "unknown format"),
    "a folder named like a mesh (and empty)": ("folder.obj", "dir", "no mesh files in the folder"),
    "no triangles": ("points.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles"),
    "empty obj": ("empty.obj", b"", "no triangles"),
    "NaN coordinate": ("nan.obj", b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "not finite"),
    "inf coordinate": ("inf.obj", b"v 0 0 0\nv 1 0 0\nv 1e999 1 0\nf 1 2 3\n", "not finite"),
    "garbage ply": ("garbage.ply", b"garbage \x00\x01", "cannot be read"),
    "garbage bytes as obj": ("random.obj", bytes(np.random.default_rng(1).integers(0, 256, 4096, np.uint8)), ""),
    "index past the vertices": ("index.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n", ""),
    "lying ply header": (
        "lying.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1000000000\nproperty float x\nproperty float y\n"
        b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n",
        "no triangles",
    ),
    "truncated binary ply": (
        "short.ply",
        trimesh.exchange.ply.export_ply(trimesh.creation.icosphere(1), encoding="binary")[:-200],
        "cannot be read",
    ),
    "truncated binary stl": ("short.stl", stl_bytes()[:8042], "truncated: 8042 of 16084 bytes"),
    "stl header only": ("header.stl", b"\x00" * 40, "truncated: 40 of at least 84 bytes"),
    "stl whose count lies": ("lying.stl", stl_bytes()[:80] + struct.pack("<I", 3) + stl_bytes()[84:], "counts 3"),
    "glb buffer view past its buffer (an empty message)": (
        "view.glb",
        glb_with(lambda d: set_path(d, "bufferViews", 0, "byteOffset", 10**6)),
        "cannot be read as GLB",
    ),
    "glb accessor count lies": (
        "count.glb",
        glb_with(lambda d: set_path(d, "accessors", 0, "count", 10**9)),
        "cannot be read as GLB",
    ),
    "gltf buffer outside its folder": (
        "escape.gltf",
        json.dumps(
            {
                "asset": {"version": "2.0"},
                "buffers": [{"uri": "../../../../etc/passwd", "byteLength": 36}],
                "bufferViews": [{"buffer": 0, "byteLength": 36}],
                "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
                "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
                "nodes": [{"mesh": 0}],
                "scenes": [{"nodes": [0]}],
            }
        ).encode(),
        "",
    ),
}


def make(tmp_path: Path, name: str, content) -> Path:
    source = tmp_path / "in" / name
    source.parent.mkdir(exist_ok=True)
    if content == "dir":
        source.mkdir()
    elif content is not None:
        source.write_bytes(content)
    return source


def run(argv, capsys) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_nothing_left(folder: Path, allowed=()) -> None:
    left = sorted(p.name for p in folder.iterdir()) if folder.exists() else []
    assert left == sorted(allowed), f"left behind in {folder}: {left}"


def assert_one_line(err: str, *parts: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"not one line: {err!r}"
    assert "Traceback" not in err
    for part in parts:
        assert part in lines[0], f"{part!r} not in {lines[0]!r}"


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_file_gives_one_line_and_writes_nothing(case, tmp_path, capsys):
    name, content, message = BAD_FILES[case]
    source = make(tmp_path, name, content)
    out = tmp_path / "out"
    code, _, err = run([source, "-o", out / "result.obj"], capsys)
    assert code == 1
    assert_one_line(err, str(source), message)
    assert_nothing_left(out)


def test_a_batch_of_every_bad_file_reports_each_and_goes_on(tmp_path, capsys):
    for name, content, _ in BAD_FILES.values():
        if content is not None and not name.endswith(".xyz") and content != "dir":
            make(tmp_path, name, content)
    make(tmp_path, "good.obj", TRIANGLE.encode())
    bad = len(list((tmp_path / "in").iterdir())) - 1
    code, stdout, err = run([tmp_path / "in", "-o", tmp_path / "out"], capsys)
    assert code == 1 and "Traceback" not in stdout + err
    assert f"1 of {bad + 1} files written" in stdout
    assert stdout.count("  failed: ") == bad
    assert_nothing_left(tmp_path / "out", ["good.obj"])


# -- text encodings ------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["latin-1", "cp1252", "utf-16"])
def test_text_files_in_other_encodings_are_read(encoding, tmp_path, capsys):
    text = "# Exporté par l'outil — modèle ½\n" + TRIANGLE
    if encoding == "latin-1":
        text = text.replace("—", "-").replace("½", "1/2")
    source = make(tmp_path, "encoded.obj", text.encode(encoding))
    code, _, err = run([source, "-o", tmp_path / "out.obj"], capsys)
    assert code == 0, err
    assert np.allclose(trimesh.load(tmp_path / "out.obj", process=False).vertex_normals, [0, 0, 1])


# -- what is written -------------------------------------------------------------------------


def test_an_obj_keeps_every_vertex_in_order(tmp_path, capsys):
    # an unreferenced vertex first and last, and faces that use each other
    # vertex once in order (V = 3F): neither dropped, nor welded as a soup
    text = "v 5 5 5\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 9 9 9\nf 2 3 4\nf 5 6 7\n"
    source = make(tmp_path, "order.obj", text.encode())
    code, _, _ = run([source, "-o", tmp_path / "out.obj"], capsys)
    assert code == 0
    written = read_obj(tmp_path / "out.obj")
    expected = [[5, 5, 5], [0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [9, 9, 9]]
    assert np.array_equal(written.vertices, expected)
    assert np.array_equal(written.vertex_normals[[0, 7]], np.zeros((2, 3)))


def test_one_file_into_an_existing_folder(tmp_path, capsys):
    source = make(tmp_path, "tri.obj", TRIANGLE.encode())
    folder = tmp_path / "out"
    folder.mkdir()
    code, _, err = run([source, "-o", folder], capsys)
    assert code == 0, err
    assert_nothing_left(folder, ["tri.obj"])


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_new_files_follow_the_umask_and_overwritten_ones_keep_their_mode(umask, tmp_path, capsys):
    source = make(tmp_path, "tri.obj", TRIANGLE.encode())
    previous = os.umask(umask)
    try:
        code, _, _ = run([source, "-o", tmp_path / "new.obj"], capsys)
        existing = tmp_path / "existing.obj"
        existing.write_text("old")
        os.chmod(existing, 0o640)
        code2, _, _ = run([source, "-o", existing], capsys)
        preview = tmp_path / "preview.png"
        code3, _, _ = run(["preview", source, "-o", preview, "--size", "32"], capsys)
    finally:
        os.umask(previous)
    assert (code, code2, code3) == (0, 0, 0)
    assert (tmp_path / "new.obj").stat().st_mode & 0o777 == 0o666 & ~umask
    assert existing.stat().st_mode & 0o777 == 0o640 and existing.read_text() != "old"
    assert preview.stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize(
    ("output", "message"),
    [
        ("parent-is-a-file/x.obj", "cannot be written: File exists"),
        ("/proc/1/x.obj", "cannot be written"),
        ("x.stl", "cannot store vertex normals"),
        ("noformat", "cannot store vertex normals in '(no suffix)'"),
    ],
)
def test_unwritable_outputs_give_one_line(output, message, tmp_path, capsys):
    source = make(tmp_path, "tri.obj", TRIANGLE.encode())
    (tmp_path / "parent-is-a-file").write_text("x")
    target = Path(output) if output.startswith("/") else tmp_path / output
    code, _, err = run([source, "-o", target], capsys)
    assert code == 1
    assert_one_line(err, str(source), message)
    assert not target.exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_gives_one_line(tmp_path, capsys):
    source = make(tmp_path, "tri.obj", TRIANGLE.encode())
    folder = tmp_path / "locked"
    folder.mkdir(mode=0o500)
    code, _, err = run([source, "-o", folder / "x.obj"], capsys)
    assert code == 1
    assert_one_line(err, "Permission denied")
    assert_nothing_left(folder)


def test_preview_failures_give_one_line(tmp_path, capsys):
    source = make(tmp_path, "tri.obj", TRIANGLE.encode())
    for target, message in ((tmp_path / "p.unknown", "unknown image format"), ("/proc/1/p.png", "cannot be written")):
        code, _, err = run(["preview", source, "-o", target], capsys)
        assert code == 1
        assert_one_line(err, str(target), message)
    code, _, err = run(["preview", tmp_path / "missing.obj"], capsys)
    assert code == 1
    assert_one_line(err, "no such file")


# -- the command as a process: a full disk, signals, a closed pipe ----------------------------


def command(*args) -> list[str]:
    return [sys.executable, "-m", "clnormals", *map(str, args)]


def test_the_command_as_a_process_writes_what_the_call_computes(tmp_path):
    # the process entry (cli.run: main, then its process settings and exit code)
    mesh = trimesh.creation.icosphere(3)
    source = make(tmp_path, "sphere.obj", trimesh.exchange.obj.export_obj(mesh).encode())
    result = subprocess.run(command(source, "-o", tmp_path / "x.obj"), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"{source}: {len(mesh.vertices):,} vertices"), result.stdout
    written = read_obj(tmp_path / "x.obj")
    loaded = meshio.load(source)
    expected = clnormals.vertex_normals(loaded.vertices, loaded.faces)
    np.testing.assert_array_equal(np.asarray(written.vertex_normals, np.float32), expected)
    assert gc.get_freeze_count() == 0  # cli.main in this process (the other tests) froze nothing


def test_a_full_disk_gives_one_line_and_leaves_nothing(tmp_path):
    source = make(tmp_path, "sphere.obj", trimesh.exchange.obj.export_obj(trimesh.creation.icosphere(4)).encode())
    out = tmp_path / "out"
    out.mkdir()

    def limit_file_size():  # ulimit -f 4 (KiB): writing past it fails with EFBIG (Python ignores SIGXFSZ)
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    result = subprocess.run(
        command(source, "-o", out / "x.obj"), capture_output=True, text=True, preexec_fn=limit_file_size, timeout=300
    )
    assert result.returncode == 1
    assert_one_line(result.stderr, str(source), "cannot be written: File too large")
    assert_nothing_left(out)


def batch_folder(tmp_path: Path, n: int) -> Path:
    folder = tmp_path / "in"
    folder.mkdir()
    text = trimesh.exchange.obj.export_obj(trimesh.creation.icosphere(5))
    for i in range(n):
        (folder / f"mesh{i:02d}.obj").write_text(text)
    return folder


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_batch_stops_cleanly(signum, code, tmp_path):
    folder = batch_folder(tmp_path, 40)
    out = tmp_path / "out"
    process = subprocess.Popen(
        command(folder, "-o", out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    first = process.stdout.readline()  # one file done: the batch is under way
    assert "mesh00.obj" in first, first + process.stderr.read()
    time.sleep(0.3)
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == code, stderr
    assert "Traceback" not in stdout + stderr
    lines = [line for line in stderr.splitlines() if "interrupted" in line]
    assert len(lines) == 1 and " of 40 files" in lines[0], stderr
    done = int(lines[0].split("interrupted after ")[1].split()[0])
    written = sorted(p.name for p in out.iterdir())
    assert all(not name.startswith(".") for name in written), f"temporary files left: {written}"
    assert len(written) in (done, done + 1) and 1 <= done < 40  # the file being written when stopped is whole or absent
    for name in written:
        assert len(trimesh.load(out / name, process=False).vertices) == 10242


def test_a_closed_stdout_ends_quietly(tmp_path):
    folder = batch_folder(tmp_path, 3)
    # the reader exits at once: every later write to stdout meets a closed pipe
    reader = subprocess.Popen(["head", "-c", "1"], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)
    process = subprocess.run(
        command(folder, "-o", tmp_path / "out"), stdout=reader.stdin, stderr=subprocess.PIPE, text=True, timeout=300
    )
    reader.stdin.close()
    reader.wait()
    assert "Traceback" not in process.stderr and "BrokenPipe" not in process.stderr, process.stderr
    assert process.returncode in (0, 141)


# -- any finite coordinates, through the command ------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
@pytest.mark.parametrize(("scale", "offset"), [(1e-22, 0.0), (1.0, 6.4e9), (1e30, 0.0), (1e-300, 0.0), (1e300, 1e3)])
def test_meshes_at_any_scale_and_offset_come_out_whole(scale, offset, suffix, tmp_path, capsys):
    # tiny (which underflowed to zero rows), Earth-centred millimetres (which were refused), huge
    sphere = trimesh.creation.icosphere(3)
    vertices = sphere.vertices * scale + offset
    source = tmp_path / "in.ply"
    # float64 PLY (trimesh's writer rounds to float32): zero normals, which the command replaces
    meshio.save(source, vertices, sphere.faces, np.zeros(vertices.shape, np.float32))
    read = trimesh.load(source, process=False).vertices  # what the file holds
    assert np.array_equal(read, vertices)
    target = tmp_path / f"out{suffix}"
    code, out, err = run([source, "-o", target], capsys)
    assert code == 0, err
    assert "0 degenerate faces" in out
    written_vertices, normals = read_with_normals(target)
    extent = np.ptp(read, axis=0).max()
    tolerance = 0.0 if suffix != ".glb" else 1e-6 * extent  # glTF positions are float32 (centred, scaled)
    assert np.abs(written_vertices - read).max() <= tolerance
    assert angles_between(normals, clnormals.vertex_normals(sphere.vertices, sphere.faces)).max() < 1e-3
    # and sane against trimesh's (angle-weighted) normals of the unit sphere
    assert angles_between(normals, sphere.vertex_normals).max() < 1.0


def read_with_normals(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Positions (a glTF node's translation applied) and the normals stored
    in the file.  Not ``force="mesh"``, which makes trimesh recompute them."""
    if path.suffix == ".obj":
        mesh = read_obj(path)
        return np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    loaded = trimesh.load(path, process=False)
    if isinstance(loaded, trimesh.Scene):
        (node,) = loaded.graph.nodes_geometry
        with np.errstate(over="ignore", invalid="ignore"):  # trimesh checks a huge scale's matrix
            transform, name = loaded.graph[node]
        mesh = loaded.geometry[name]
        return mesh.vertices @ transform[:3, :3].T + transform[:3, 3], np.asarray(mesh.vertex_normals)
    return np.asarray(loaded.vertices), np.asarray(loaded.vertex_normals)


def angles_between(a, b) -> np.ndarray:
    from clnormals.metrics import angles_deg

    return angles_deg(np.asarray(a, np.float64), np.asarray(b, np.float64))


# -- failures that are nobody's fault in particular ---------------------------------------------


def test_an_unexpected_exception_with_an_empty_message_is_one_line(tmp_path, capsys, monkeypatch):
    # the handler itself once failed on such an exception, and the batch died there
    import clnormals.convert

    def broken(source, target, options):
        raise RuntimeError()

    make(tmp_path, "a.obj", TRIANGLE.encode())
    make(tmp_path, "b.obj", TRIANGLE.encode())
    monkeypatch.setattr(clnormals.convert, "convert", broken)
    code, out, err = run([tmp_path / "in", "-o", tmp_path / "out"], capsys)
    assert code == 1 and "Traceback" not in out + err
    assert out.count("failed: ") == 2 and "RuntimeError" in out


def test_demo_into_an_unwritable_folder_is_one_line(capsys):
    code, _, err = run(["demo", "--out", "/proc/1/clnormals-demo"], capsys)
    assert code == 1
    assert_one_line(err, "clnormals: error:")
