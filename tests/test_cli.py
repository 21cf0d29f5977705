"""The clnormals command end to end: files in every format, normals read back
equal to what was computed, batch mode with a corrupt file, the preview
picture, every bad input; and diagnose()."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import clnormals
from clnormals import cli, diagnose

from .helpers import REAL_MESHES, load_real_mesh


def read_back(path) -> trimesh.Trimesh:
    """The written mesh, with the normals stored in the file (not recomputed).
    An OBJ is parsed here, line by line: trimesh's reader drops or reorders
    unreferenced vertices, which the command keeps."""
    if str(path).endswith(".obj"):
        return read_obj(path)
    loaded = trimesh.load(path, process=False)
    if isinstance(loaded, trimesh.Scene):
        (loaded,) = loaded.geometry.values()
    return loaded


def read_obj(path) -> trimesh.Trimesh:
    """``v``, ``vn`` and ``f`` lines of an OBJ as written by the command
    (one normal per vertex, faces ``f a//a b//b c//c``)."""
    vertices, normals, faces = [], [], []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        words = line.split()
        if words and words[0] in ("v", "vn"):
            (vertices if words[0] == "v" else normals).append([float(w) for w in words[1:4]])
        elif words and words[0] == "f":
            faces.append([int(w.split("/")[0]) - 1 for w in words[1:4]])
    return trimesh.Trimesh(vertices, faces, vertex_normals=normals, process=False)


def noisy_sphere() -> trimesh.Trimesh:
    sphere = trimesh.creation.icosphere(3)
    rng = np.random.default_rng(0)
    return trimesh.Trimesh(sphere.vertices * (1 + 0.05 * rng.standard_normal((len(sphere.vertices), 1))), sphere.faces)


def run(argv, capsys) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# -- diagnose ----------------------------------------------------------------------------------


def test_diagnose_counts_every_defect():
    cube = trimesh.creation.box()
    clean = diagnose(cube.vertices, cube.faces)
    assert clean.watertight and sum(list(clean.counts().values())[2:]) == 0
    vertices = np.vstack([cube.vertices, [[5.0, 5.0, 5.0], [0.5, 0.5, 0.5]]])  # an isolated vertex, and one more
    faces = cube.faces.copy()
    faces[0] = faces[0][::-1]  # flipped: its three edges now disagree with their neighbours
    extra = [[0, 1, 9], [3, 3, 4]]  # a third face on edge (0, 1) if it is an edge; a repeated index
    report = diagnose(vertices, np.vstack([faces, extra]))
    assert report.isolated_vertices.tolist() == [8]
    assert 13 in report.degenerate_faces.tolist()
    assert len(report.inconsistent_edges) >= 2 and not report.watertight
    open_box = diagnose(cube.vertices, cube.faces[2:])
    assert len(open_box.boundary_edges) == 4
    fin = diagnose(np.vstack([cube.vertices, [[0, 0, 3.0]]]), np.vstack([cube.faces, [[*cube.faces[0][:2], 8]]]))
    assert len(fin.non_manifold_edges) == 1
    assert "boundary edges" in str(open_box)


def _literal_diagnosis(vertices, faces):
    """diagnose's arrays by a plain loop over the faces (an oracle for it)."""
    vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    degenerate, half_edges = [], {}
    for f, (i, j, k) in enumerate(faces):
        a, b = vertices[j] - vertices[i], vertices[k] - vertices[i]
        cross = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
        if len({i, j, k}) < 3 or not any(cross):
            degenerate.append(f)
        if len({i, j, k}) < 3:
            continue
        for head, tail in ((i, j), (j, k), (k, i)):
            half_edges.setdefault((min(head, tail), max(head, tail)), []).append(head < tail)
    edges = sorted(half_edges)
    used = set(faces.ravel().tolist())
    return {
        "degenerate_faces": degenerate,
        "isolated_vertices": [v for v in range(len(vertices)) if v not in used],
        "boundary_edges": [e for e in edges if len(half_edges[e]) == 1],
        "non_manifold_edges": [e for e in edges if len(half_edges[e]) > 2],
        "inconsistent_edges": [e for e in edges if len(half_edges[e]) == 2 and sum(half_edges[e]) != 1],
    }


@pytest.mark.parametrize("seed", range(8))
def test_diagnose_matches_a_literal_loop(seed):
    """On small random meshes full of repeated indices, zero-area faces,
    edges of one, two and more faces and unused vertices."""
    rng = np.random.default_rng(seed)
    vertices = rng.integers(0, 3, (30, 3)).astype(np.float64)  # a coarse grid: many collinear triples
    faces = rng.integers(0, 25, (60, 3))  # vertices 25-29 unused
    report = diagnose(vertices, faces)
    for name, expected in _literal_diagnosis(vertices, faces).items():
        got = getattr(report, name)
        assert got.dtype == np.int64, name
        assert got.tolist() == [list(e) if isinstance(e, tuple) else e for e in expected], name


# -- files in and out ---------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb", ".gltf"])
def test_round_trip_normals_equal_what_was_computed(suffix, tmp_path, capsys):
    mesh = noisy_sphere()
    source = tmp_path / "sphere.ply"
    mesh.export(source)
    target = tmp_path / f"out{suffix}"
    code, out, _ = run([source, "-o", target, "--weighting", "angle"], capsys)
    assert code == 0 and "wrote" in out and "0 degenerate faces" in out
    back = read_back(target)
    expected = clnormals.vertex_normals(mesh.vertices, mesh.faces, weighting="angle")
    assert len(back.vertices) == len(mesh.vertices)
    assert np.abs(back.vertex_normals - expected).max() <= 1e-6
    lengths = np.linalg.norm(np.asarray(back.vertex_normals, np.float32), axis=1)
    assert np.abs(lengths - 1).max() < 1e-6


@pytest.mark.parametrize("suffix", [".off", ".glb", ".stl", ".obj"])
def test_every_readable_format_is_read(suffix, tmp_path, capsys):
    mesh = noisy_sphere()
    source = tmp_path / f"in{suffix}"
    mesh.export(source)
    code, out, _ = run([source, "-o", tmp_path / "out.ply"], capsys)
    assert code == 0 and "1,280 faces" in out
    back = read_back(tmp_path / "out.ply")
    welded, _ = clnormals.weld(mesh.vertices)  # STL comes back as a soup, welded
    assert len(back.vertices) == len(welded) == len(mesh.vertices)
    expected = clnormals.vertex_normals(back.vertices, back.faces)
    assert np.abs(back.vertex_normals - expected).max() <= 1e-6


@pytest.mark.skipif(not REAL_MESHES, reason="no ../shared/meshes")
@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_real_mesh_round_trip(suffix, tmp_path, capsys):
    # every vertex of the file, in order: the command keeps unreferenced ones (zero normals)
    bunny = trimesh.load(clnormals_mesh_path("stanford-bunny.obj"), process=False, maintain_order=True)
    target = tmp_path / f"bunny{suffix}"
    code, out, _ = run([clnormals_mesh_path("stanford-bunny.obj"), "-o", target], capsys)
    assert code == 0 and "223 boundary edges" in out
    used = np.unique(bunny.faces)  # glTF stores unreferenced vertices' zero normals as +z
    assert np.abs(read_back(target).vertex_normals - clnormals.vertex_normals(bunny))[used].max() <= 1e-6


def clnormals_mesh_path(name: str):
    from .helpers import MESH_DIR

    return MESH_DIR / name


def crease_source(tmp_path):
    """An STL soup of the fandisk when present, else of a cylinder."""
    if REAL_MESHES:
        mesh = load_real_mesh("fandisk.obj")
    else:
        mesh = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=48)
    path = tmp_path / "part.stl"
    mesh.export(path)
    return path


def test_an_stl_soup_comes_out_with_sharp_creases(tmp_path, capsys):
    source = crease_source(tmp_path)
    target = tmp_path / "part.glb"
    code, out, _ = run([source, "-o", target, "--crease", 30], capsys)
    assert code == 0 and "welded" in out and "distinct normals per vertex" in out
    soup = trimesh.load(source, process=False)
    points, index = clnormals.weld(soup.vertices)
    faces = index[soup.faces]
    corners = clnormals.corner_normals(points, faces, crease_angle=30)
    expected_vertices, expected_normals, _, source_vertex = clnormals.split_vertices(points, faces, corners)
    back = read_back(target)
    assert len(back.vertices) == len(expected_vertices) > len(points)  # creases split vertices
    assert np.abs(back.vertex_normals - expected_normals).max() <= 1e-6
    per_vertex = np.bincount(source_vertex)
    assert (per_vertex == 1).sum() > 0.5 * len(points)  # smooth away from the creases
    assert f"{(per_vertex == 1).sum():,} with 1" in out


def test_a_cube_with_creases_has_axis_normals(tmp_path, capsys):
    source = tmp_path / "cube.obj"
    trimesh.creation.box().export(source)
    code, _, _ = run([source, "-o", tmp_path / "cube_out.obj", "--crease", 30, "--rule", "fan"], capsys)
    back = read_back(tmp_path / "cube_out.obj")
    assert code == 0 and len(back.vertices) == 24
    assert np.allclose(np.sort(np.abs(back.vertex_normals), axis=1), [0, 0, 1])


def test_batch_mode_continues_past_a_corrupt_file(tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    noisy_sphere().export(folder / "a.ply")
    trimesh.creation.box().export(folder / "b.obj")
    (folder / "corrupt.obj").write_text("this is not a mesh\n")
    (folder / "notes.txt").write_text("ignored: not a mesh format")
    code, out, _ = run([folder, "-o", tmp_path / "out"], capsys)
    assert code == 1
    assert "2 of 3 files written" in out and "failed: " in out and "corrupt.obj" in out
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.ply", "b.obj"]
    code, _, _ = run([folder / "a.ply", folder / "b.obj", "-o", tmp_path / "out2"], capsys)
    assert code == 0 and len(list((tmp_path / "out2").iterdir())) == 2


@pytest.mark.parametrize(
    ("content", "suffix", "message"),
    [
        (None, ".obj", "no such file"),
        ("v 0 0 0\n", ".xyz", "unknown format"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", ".obj", "no triangles"),
        ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", ".obj", "not finite"),
        ("garbage \x00\x01", ".ply", "cannot be read"),
    ],
)
def test_bad_files_give_one_line_errors_and_write_nothing(content, suffix, message, tmp_path, capsys):
    source = tmp_path / f"mesh{suffix}"
    if content is not None:
        source.write_text(content)
    target = tmp_path / "out.obj"
    code, _, err = run([source, "-o", target], capsys)
    assert code != 0 and message in err and str(source) in err
    assert len(err.strip().splitlines()) == 1
    assert not target.exists() and not list(tmp_path.glob(".out*"))


def test_polygons_are_triangulated_with_a_note(tmp_path, capsys):
    source = tmp_path / "quads.obj"
    source.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nf 1 2 3 4\nf 2 5 6 3\n")
    code, out, _ = run([source, "-o", tmp_path / "tri.obj"], capsys)
    assert code == 0 and "2 faces with more than 3 sides were triangulated" in out
    assert np.allclose(read_back(tmp_path / "tri.obj").vertex_normals, [0, 0, 1])


def test_the_input_is_not_overwritten_unless_asked(tmp_path, capsys):
    source = tmp_path / "sphere.obj"
    noisy_sphere().export(source)
    before = source.read_bytes()
    code, _, err = run([source, "-o", source], capsys)
    assert code == 1 and "refusing to overwrite" in err and source.read_bytes() == before
    code, _, _ = run([source, "-o", source, "--overwrite"], capsys)
    assert code == 0 and source.read_bytes() != before
    code, _, err = run([source, "-o", tmp_path / "x.stl"], capsys)
    assert code == 1 and "cannot store vertex normals" in err
    code, _, _ = run([source], capsys)  # default name beside the input
    assert code == 0 and (tmp_path / "sphere_normals.obj").exists()


def test_numpy_backend_and_device_choice(tmp_path, capsys):
    source = tmp_path / "sphere.obj"
    noisy_sphere().export(source)
    code, out, _ = run([source, "-o", tmp_path / "n.obj", "--backend", "numpy"], capsys)
    assert code == 0 and "numpy" in out
    code, out, _ = run([source, "-o", tmp_path / "d.obj", "--device", 0], capsys)
    assert code == 0
    with pytest.raises(SystemExit, match="--device 99"):
        cli.main([str(source), "-o", str(tmp_path / "e.obj"), "--device", "99"])


# -- preview -----------------------------------------------------------------------------------


def test_preview_has_three_different_panels(tmp_path, capsys):
    from PIL import Image

    source = crease_source(tmp_path)
    target = tmp_path / "preview.png"
    code, out, _ = run(["preview", source, "-o", target, "--crease", 30, "--size", 200], capsys)
    assert code == 0 and "wrote" in out
    image = np.asarray(Image.open(target).convert("RGB"), np.float64)
    assert image.shape == (200, 600, 3)
    panels = [image[:, 200 * k : 200 * (k + 1)] for k in range(3)]
    for panel in panels:
        covered = np.any(np.abs(panel - panel[-1, -1]) > 10, axis=2).mean()  # not background
        assert 0.1 < covered < 0.95 and panel.std() > 10
    for a in range(3):
        for b in range(a + 1, 3):
            assert np.abs(panels[a] - panels[b]).mean() > 0.5, (a, b)


def test_preview_lights_the_outside_of_a_closed_mesh():
    from clnormals.preview import preview

    sphere = trimesh.creation.icosphere(4)
    image = np.asarray(preview(sphere.vertices, sphere.faces, size=160).convert("L"), np.float64)
    smooth = image[:, 160:320]
    center = smooth[60:100, 60:100]
    assert center.mean() > 120  # lit, not black: normals point outward, towards the camera


def test_info_runs(capsys):
    code, out, _ = run(["info"], capsys)
    assert code == 0 and "kernel folder" in out and "default device" in out
    from clnormals.backends.opencl import choose_device, ring

    said = "yes, measured fast" if ring.measured_fast_on(choose_device().device) else "no, not measured fast"
    line = next(line for line in out.splitlines() if line.startswith("one-ring kernel under method='auto'"))
    assert said in line


def test_diagnose_edges_match_a_plain_count():
    # an independent count of each undirected edge and its directions
    from collections import Counter

    rng = np.random.default_rng(17)
    vertices = rng.normal(size=(30, 3))
    faces = np.concatenate([rng.integers(0, 30, (120, 3)), [[1, 2, 3], [3, 2, 1], [1, 2, 3]]])
    report = clnormals.diagnose(vertices, faces)
    proper = [f for f in faces.tolist() if len(set(f)) == 3]
    directed = Counter((f[k], f[(k + 1) % 3]) for f in proper for k in range(3))
    undirected = Counter()
    for (a, b), n in directed.items():
        undirected[min(a, b), max(a, b)] += n
    boundary = sorted(e for e, n in undirected.items() if n == 1)
    non_manifold = sorted(e for e, n in undirected.items() if n > 2)
    inconsistent = sorted(e for e, n in undirected.items() if n == 2 and directed[e] != 1)
    assert report.boundary_edges.tolist() == [list(e) for e in boundary]
    assert report.non_manifold_edges.tolist() == [list(e) for e in non_manifold]
    assert report.inconsistent_edges.tolist() == [list(e) for e in inconsistent]
