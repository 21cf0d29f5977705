"""clnormals.usd on USD files the tests write: a twisting cylinder over 48
frames, a cube with creases, a quad mesh, a left-handed mesh and a mesh whose
topology changes mid-sequence.  The normals read back from the written file
at every time code equal vertex_normals / corner_normals of that frame's
points, and USD's validators accept the file."""

from __future__ import annotations

import numpy as np
import pytest

import clnormals
from clnormals.metrics import angles_deg

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, Vt  # noqa: E402

cu = pytest.importorskip("clnormals.usd")


def write_mesh(path, points_by_time: dict, counts, indices, *, orientation="rightHanded", scheme="none"):
    """A stage with one Mesh /World/Shape (under a transformed Xform)."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    world.AddTranslateOp().Set((10.0, 0.0, 0.0))  # normals stay in the prim's own space
    mesh = UsdGeom.Mesh.Define(stage, "/World/Shape")
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray([int(c) for c in counts]))
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray([int(i) for i in indices]))
    mesh.GetOrientationAttr().Set(orientation)
    mesh.GetSubdivisionSchemeAttr().Set(scheme)
    for t, points in points_by_time.items():
        value = Vt.Vec3fArray.FromNumpy(np.asarray(points, np.float32))
        mesh.GetPointsAttr().Set(value, Usd.TimeCode.Default() if t is None else t)
    times = [t for t in points_by_time if t is not None]
    if times:
        stage.SetStartTimeCode(min(times))
        stage.SetEndTimeCode(max(times))
    stage.SetDefaultPrim(world.GetPrim())
    stage.GetRootLayer().Save()
    return stage


def cylinder(around=32, along=12):
    """Quads of a cylinder's side: (points, counts, indices, quad faces)."""
    theta = 2 * np.pi * np.arange(around) / around
    z = np.linspace(-1, 1, along)
    points = np.array([[np.cos(t), np.sin(t), h] for h in z for t in theta])
    quads = [
        [i * around + j, i * around + (j + 1) % around, (i + 1) * around + (j + 1) % around, (i + 1) * around + j]
        for i in range(along - 1)
        for j in range(around)
    ]
    return points, [4] * len(quads), np.ravel(quads)


def twisted(points, t):
    angle = 0.05 * t * points[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack([c * points[:, 0] - s * points[:, 1], s * points[:, 0] + c * points[:, 1], points[:, 2]])


def read_normals(path, time_code):
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Shape"))
    return np.asarray(mesh.GetNormalsAttr().Get(time_code), np.float64), mesh.GetNormalsInterpolation()


def fan_faces(counts, indices):
    faces, _ = cu.triangulate(np.asarray(counts), np.asarray(indices), False)
    return faces


def validator_errors(path) -> list[str]:
    from pxr import UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    errors = context.Validate(Usd.Stage.Open(str(path)))
    return [str(e.GetMessage()) for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error]


def test_a_twisting_cylinder_at_every_time_code(tmp_path):
    points, counts, indices = cylinder()
    source = tmp_path / "twist.usda"
    write_mesh(source, {t: twisted(points, t) for t in range(48)}, counts, indices)
    before = source.read_bytes()
    target = tmp_path / "twist_normals.usdc"
    report = cu.add_normals(source, target)
    assert source.read_bytes() == before  # the input is never modified
    assert report.frames == 48 and report.prims[0].samples == 48 and report.prims[0].interpolation == "vertex"
    faces = fan_faces(counts, indices)
    for t in range(48):
        normals, interpolation = read_normals(target, t)
        expected = clnormals.vertex_normals(twisted(points, t).astype(np.float32), faces)
        assert interpolation == "vertex"
        assert np.abs(normals - expected).max() <= 1e-6, t
    assert validator_errors(target) == []


def test_a_cube_with_creases_gets_face_varying_axis_normals(tmp_path):
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    source = tmp_path / "cube.usda"
    write_mesh(source, {None: corners}, [4] * 6, np.ravel(quads))
    target = tmp_path / "cube_normals.usda"
    report = cu.add_normals(source, target, crease_angle=30.0)
    assert report.prims[0].interpolation == "faceVarying"
    normals, interpolation = read_normals(target, Usd.TimeCode.Default())
    assert interpolation == "faceVarying" and normals.shape == (24, 3)
    # every corner of a face gets that face's outward axis normal
    centre = corners[np.ravel(quads)].reshape(6, 4, 3).mean(axis=1) - 0.5
    expected = np.repeat(np.round(2 * centre), 4, axis=0)
    assert np.abs(normals - expected).max() <= 1e-6
    assert validator_errors(target) == []


def test_a_quad_mesh_with_creases_equals_corner_normals_of_its_triangles(tmp_path):
    points, counts, indices = cylinder(around=12, along=5)
    rng = np.random.default_rng(0)
    frames = {t: points + 0.03 * rng.standard_normal(points.shape) for t in range(1, 6)}
    source = tmp_path / "quads.usdc"
    write_mesh(source, frames, counts, indices)
    target = tmp_path / "quads_normals.usdc"
    cu.add_normals(source, target, crease_angle=20.0, rule="fan")
    faces, tri_corners = cu.triangulate(np.asarray(counts), np.asarray(indices), False)
    for t, frame in frames.items():
        normals, _ = read_normals(target, t)
        triangles = clnormals.corner_normals(frame.astype(np.float32), faces, crease_angle=20.0, rule="fan")
        expected = cu._polygon_corner_normals(triangles, tri_corners, len(indices))
        assert np.abs(normals - expected).max() <= 1e-6
        # each polygon corner is one of its triangles' corners, or their mean
        assert angles_deg(normals, expected).max() < 1e-3
    assert validator_errors(target) == []


def test_a_left_handed_mesh_keeps_its_outward_normals(tmp_path):
    points, counts, indices = cylinder()
    right, left = tmp_path / "right.usda", tmp_path / "left.usda"
    write_mesh(right, {None: points}, counts, indices)
    # the same surface, each polygon listed the other way round (from the same
    # first corner, so the fans are the same triangles), marked leftHanded
    quads = np.asarray(indices).reshape(-1, 4)
    reversed_indices = np.column_stack([quads[:, 0], quads[:, 3], quads[:, 2], quads[:, 1]]).ravel()
    write_mesh(left, {None: points}, counts, reversed_indices, orientation="leftHanded")
    cu.add_normals(right, tmp_path / "right_n.usda")
    cu.add_normals(left, tmp_path / "left_n.usda")
    a, _ = read_normals(tmp_path / "right_n.usda", Usd.TimeCode.Default())
    b, _ = read_normals(tmp_path / "left_n.usda", Usd.TimeCode.Default())
    assert angles_deg(a, b).max() < 1e-4
    outward = points.copy()
    outward[:, 2] = 0
    assert (np.sum(a * outward, axis=1) > 0).all()
    assert validator_errors(tmp_path / "left_n.usda") == []


def test_a_changing_topology_and_a_subdivision_surface_are_refused_with_a_note(tmp_path):
    points, counts, indices = cylinder(around=8, along=3)
    source = tmp_path / "changing.usda"
    stage = write_mesh(source, {t: points for t in range(4)}, counts, indices)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Shape"))
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray([int(i) for i in indices]), 0)
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray([int(i) for i in np.roll(indices, 4)]), 2)
    subdivided = UsdGeom.Mesh.Define(stage, "/World/Smooth")
    subdivided.GetFaceVertexCountsAttr().Set(Vt.IntArray([3]))
    subdivided.GetFaceVertexIndicesAttr().Set(Vt.IntArray([0, 1, 2]))
    subdivided.GetPointsAttr().Set(Vt.Vec3fArray([(0, 0, 0), (1, 0, 0), (0, 1, 0)]))
    stage.GetRootLayer().Save()
    report = cu.add_normals(source, tmp_path / "out.usda")
    notes = {p.path: p.note for p in report.prims}
    assert "topology changes at time 2" in notes["/World/Shape"]
    assert "subdivisionScheme" in notes["/World/Smooth"]
    again = cu.add_normals(source, tmp_path / "out2.usda", subdivided=True)
    assert {p.path: p.samples for p in again.prims}["/World/Smooth"] == 1


def test_time_range_and_files_refused(tmp_path):
    points, counts, indices = cylinder(around=8, along=3)
    source = tmp_path / "range.usda"
    write_mesh(source, {t: twisted(points, t) for t in range(10)}, counts, indices)
    report = cu.add_normals(source, tmp_path / "r.usda", time_range=(3, 6))
    assert report.frames == 4
    stage = Usd.Stage.Open(str(tmp_path / "r.usda"))
    times = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Shape")).GetNormalsAttr().GetTimeSamples()
    assert times == [3.0, 4.0, 5.0, 6.0]
    for target, message in ((source, "refusing to overwrite"), (tmp_path / "x.usdz", "cannot write '.usdz'")):
        with pytest.raises(cu.UsdError, match=message):
            cu.add_normals(source, target)
    with pytest.raises(cu.UsdError, match="no such file"):
        cu.add_normals(tmp_path / "missing.usd", tmp_path / "y.usd")


def test_the_command_on_an_animation(tmp_path, capsys):
    from clnormals import cli

    points, counts, indices = cylinder(around=16, along=6)
    source = tmp_path / "anim.usd"
    write_mesh(source, {t: twisted(points, t) for t in range(12)}, counts, indices)
    target = tmp_path / "anim_normals.usd"
    code = cli.main([str(source), "-o", str(target), "--crease", "30", "--frames", "2:5"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "1 of 1 meshes, 4 frames" in out and "faceVarying" in out
    _, interpolation = read_normals(target, 3)
    assert interpolation == "faceVarying"
    code = cli.main([str(tmp_path / "missing.usd"), "-o", str(target)])
    _, err = capsys.readouterr()
    assert code == 1 and "no such file" in err and len(err.strip().splitlines()) == 1
    assert Sdf.Layer.FindOrOpen(str(target)) is not None
