"""USD: frames/s of a deforming 0.56M-vertex cache end to end through
``clnormals.usd.add_normals`` (read points, normals, author them, save),
against the same frames computed from numpy (``NormalsPipeline.map``), and
the share of USD reading and writing (each timed alone).

    python benchmarks/usd_frames.py [--frames 100]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, Vt

import clnormals
import clnormals.usd as cu

try:
    from benchmarks.common import copy_bandwidth, machine, standard_mesh, twisted
except ImportError:
    from common import copy_bandwidth, machine, standard_mesh, twisted


def write_cache(path: Path, vertices: np.ndarray, faces: np.ndarray, n_frames: int) -> None:
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    mesh = UsdGeom.Mesh.Define(stage, "/Bunny")
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(faces, np.int32).ravel()))
    mesh.GetSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)
    for t in range(n_frames):
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(twisted(vertices, t)), t)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(n_frames - 1)
    stage.GetRootLayer().Save()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    args = parser.parse_args()
    print(json.dumps(machine(), default=str))
    print(f"copy bandwidth: {copy_bandwidth()['median_GBps']:.1f} GB/s\n")
    _, vertices, faces = standard_mesh("bunny-sub2")
    vertices = np.asarray(vertices, np.float32)
    folder = Path(tempfile.mkdtemp(prefix="clnormals-usd-"))
    try:
        source, target = folder / "cache.usdc", folder / "cache_normals.usdc"
        start = time.perf_counter()
        write_cache(source, vertices, faces, args.frames)
        print(
            f"wrote the cache ({args.frames} frames, {source.stat().st_size / 1e6:.0f} MB) in "
            f"{time.perf_counter() - start:.1f} s\n"
        )
        rows = {}
        start = time.perf_counter()
        report = cu.add_normals(source, target)
        rows["USD end to end: add_normals (read, normals, author, save)"] = time.perf_counter() - start
        assert report.frames == args.frames
        topology = clnormals.Topology(faces, len(vertices))
        frames = [twisted(vertices, t) for t in range(args.frames)]
        start = time.perf_counter()
        with clnormals.NormalsPipeline(topology) as pipe:
            results = list(pipe.map(frames))
        rows["numpy frames in memory: NormalsPipeline.map"] = time.perf_counter() - start
        stage = Usd.Stage.Open(str(source))
        points = UsdGeom.Mesh(stage.GetPrimAtPath("/Bunny")).GetPointsAttr()
        start = time.perf_counter()
        for t in range(args.frames):
            float(np.asarray(points.Get(t), np.float32).sum())  # touched, not only mapped
        rows["  reading the points alone"] = time.perf_counter() - start
        scratch = Usd.Stage.CreateNew(str(folder / "scratch.usdc"))
        normals = UsdGeom.Mesh.Define(scratch, "/Bunny").GetNormalsAttr()
        start = time.perf_counter()
        for t, result in enumerate(results):
            normals.Set(Vt.Vec3fArray.FromNumpy(result), t)
        scratch.GetRootLayer().Save()
        rows["  authoring and saving the normals alone"] = time.perf_counter() - start
        total = rows["USD end to end: add_normals (read, normals, author, save)"]
        print(f"{args.frames} frames of bunny-sub2 ({len(vertices):,} vertices), smooth normals\n")
        print("| case | seconds | frames/s | share of the USD run |")
        print("|---|---|---|---|")
        for name, seconds in rows.items():
            print(f"| {name} | {seconds:.2f} | {args.frames / seconds:.1f} | {100 * seconds / total:.0f}% |")
        reopened = Usd.Stage.Open(str(target))  # held: a prim is valid only while its stage lives
        written = UsdGeom.Mesh(reopened.GetPrimAtPath("/Bunny")).GetNormalsAttr()
        assert np.abs(np.asarray(written.Get(args.frames - 1)) - results[-1]).max() <= 1e-6
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
