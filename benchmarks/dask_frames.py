"""Dask: frames/s of a deforming 0.56M-vertex cache through clnormals.dask
with 1 and 2 worker processes against the single-process ``map`` loop, the
overhead per chunk, and files/s of a 50-mesh batch, serial command against
``--workers 2``.

Frames are made where they are computed (a twist of bunny-sub2, frame t
from t alone), so that neither side holds the cache in memory or ships it;
each frame's normals are reduced to their sum there, the same work on both
sides.  Cluster start-up is reported apart from the frames' time.

    python benchmarks/dask_frames.py [--frames 200] [--chunk 10] [--files 50]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dask.array as da
import numpy as np
from distributed import Client, LocalCluster

import clnormals
import clnormals.dask as cd

try:
    from benchmarks.common import SHARED_MESHES, copy_bandwidth, machine, standard_mesh, twisted
except ImportError:
    from common import SHARED_MESHES, copy_bandwidth, machine, standard_mesh, twisted


def frame_block(block_info, vertices) -> np.ndarray:
    start, stop = block_info[None]["array-location"][0]
    return np.stack([twisted(vertices, t) for t in range(start, stop)])


def lazy_frames(vertices: np.ndarray, n_frames: int, chunk: int):
    """(T, V, 3) float32, each chunk computed on its worker."""
    return da.map_blocks(
        frame_block,
        vertices=vertices,
        chunks=(
            tuple([chunk] * (n_frames // chunk) + ([n_frames % chunk] if n_frames % chunk else [])),
            (len(vertices),),
            (3,),
        ),
        dtype=np.float32,
    )


def loop_seconds(vertices, topology, n_frames: int) -> float:
    start = time.perf_counter()
    with clnormals.NormalsPipeline(topology) as pipe:
        sums = [float(normals.sum()) for normals in pipe.map(twisted(vertices, t) for t in range(n_frames))]
    assert len(sums) == n_frames
    return time.perf_counter() - start


def dask_seconds(client, vertices, topology, n_frames: int, chunk: int) -> float:
    normals = cd.vertex_normals(lazy_frames(vertices, n_frames, chunk), topology)
    start = time.perf_counter()
    sums = normals.sum(axis=(1, 2)).compute()
    assert sums.shape == (n_frames,)
    return time.perf_counter() - start


def frames_table(n_frames: int, chunk: int, rounds: int) -> list[str]:
    _, vertices, faces = standard_mesh("bunny-sub2")
    vertices = np.asarray(vertices, np.float32)
    topology = clnormals.Topology(faces, len(vertices))
    tiny = clnormals.Topology(np.array([[0, 1, 2]]), 3)
    tiny_vertices = np.eye(3, dtype=np.float32)
    rows = {"single process, NormalsPipeline.map": [loop_seconds(vertices, topology, n_frames) for _ in range(rounds)]}
    starts = {}
    for workers in (1, 2):
        start = time.perf_counter()
        with (
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
            Client(cluster) as client,
        ):
            dask_seconds(client, vertices, topology, 2 * chunk * workers, chunk)  # contexts, programs, upload
            starts[workers] = time.perf_counter() - start
            rows[f"Dask, {workers} worker process{'es' if workers > 1 else ''}"] = [
                dask_seconds(client, vertices, topology, n_frames, chunk) for _ in range(rounds)
            ]
            # per chunk: the same number of chunks of a 3-vertex mesh, all overhead
            dask_seconds(client, tiny_vertices, tiny, n_frames, chunk)
            rows[f"  overhead per chunk, {workers} worker(s)"] = [
                dask_seconds(client, tiny_vertices, tiny, n_frames, chunk) / -(-n_frames // chunk)
                for _ in range(rounds)
            ]
    lines = [
        f"{n_frames} frames of bunny-sub2 ({len(vertices):,} vertices), chunks of {chunk} frames, median of {rounds}",
        "",
        "| case | seconds | frames/s | vs the single process |",
        "|---|---|---|---|",
    ]
    base = statistics.median(rows["single process, NormalsPipeline.map"])
    for name, times in rows.items():
        median = statistics.median(times)
        if name.startswith("  overhead"):
            lines.append(f"| {name.strip()} | {1e3 * median:.1f} ms | | |")
        else:
            lines.append(f"| {name} | {median:.2f} | {n_frames / median:.1f} | {base / median:.2f}x |")
    lines.append("")
    lines += [f"cluster start, {w} worker(s), first chunks included: {s:.1f} s" for w, s in starts.items()]
    return lines


def files_table(n_files: int) -> list[str]:
    sources = sorted(SHARED_MESHES.glob("*.obj")) if SHARED_MESHES.is_dir() else []
    if not sources:
        return ["(no ../shared/meshes: files/s skipped)"]
    folder = Path(tempfile.mkdtemp(prefix="clnormals-batch-"))
    try:
        (folder / "in").mkdir()
        for i in range(n_files):
            shutil.copy(sources[i % len(sources)], folder / "in" / f"{i:02d}-{sources[i % len(sources)].name}")
        lines = [f"| batch of {n_files} meshes (the shared meshes, cycled) | seconds | files/s |", "|---|---|---|"]
        for name, extra in (("serial command", []), ("--workers 2 (cluster start included)", ["--workers", "2"])):
            out = folder / f"out-{len(extra)}"
            start = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-m", "clnormals", str(folder / "in"), "-o", str(out), *extra],
                capture_output=True,
                text=True,
            )
            seconds = time.perf_counter() - start
            written = len(list(out.iterdir())) if out.exists() else 0
            assert done.returncode == 0 and written == n_files, done.stderr[-2000:]
            lines.append(f"| {name} | {seconds:.1f} | {n_files / seconds:.2f} |")
        return lines
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--chunk", type=int, default=10)
    parser.add_argument("--files", type=int, default=50)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps(machine(), default=str))
    print(f"copy bandwidth: {copy_bandwidth()['median_GBps']:.1f} GB/s\n")
    print("\n".join(frames_table(args.frames, args.chunk, args.rounds)))
    print()
    print("\n".join(files_table(args.files)))


if __name__ == "__main__":
    main()
