"""clnormals.dask on a real distributed.LocalCluster of 2 worker processes:
frames in chunks bitwise equal to the single-process pipeline (vertex,
corner, grid and heightfield normals), the topology shipped once per worker,
a killed worker that loses nothing, Zarr in and out in bounded memory, and
batches of files with a corrupt one."""

from __future__ import annotations

import os
import signal
import time
import tracemalloc

import numpy as np
import pytest
import trimesh

import clnormals

dask = pytest.importorskip("dask")
distributed = pytest.importorskip("distributed")
da = pytest.importorskip("dask.array")
cd = pytest.importorskip("clnormals.dask")


@pytest.fixture(scope="module")
def client():
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


def deforming(n_frames: int, subdivisions: int = 3, seed: int = 0):
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    vertices = sphere.vertices.astype(np.float32)
    rng = np.random.default_rng(seed)
    frames = np.stack(
        [vertices + 0.02 * rng.standard_normal(vertices.shape).astype(np.float32) for _ in range(n_frames)]
    )
    return frames, clnormals.Topology(sphere.faces, len(vertices))


def serial(frames, topology, **options) -> np.ndarray:
    with clnormals.NormalsPipeline(topology, **options) as pipe:
        return np.stack([pipe.compute(frame) for frame in frames])


def counts(client) -> dict:
    return client.run(cd.worker_counts)


def shipped(before: dict, after: dict) -> dict:
    return {worker: after[worker]["topologies"] - before.get(worker, {}).get("topologies", 0) for worker in after}


@pytest.mark.parametrize("kind", ["vertex", "corner"])
def test_chunks_on_two_workers_equal_the_pipeline_bit_for_bit(kind, client):
    frames, topology = deforming(48)
    lazy = da.from_array(frames, chunks=(4, -1, -1))
    if kind == "vertex":
        result, expected = cd.vertex_normals(lazy, topology), serial(frames, topology)
    else:
        result = cd.corner_normals(lazy, topology, crease_angle=40.0, rule="fan")
        expected = serial(frames, topology, crease_angle=40.0, rule="fan")
    assert result.chunks[0] == lazy.chunks[0] and result.dtype == np.float32
    before = counts(client)
    computed = result.compute()
    after = counts(client)
    assert computed.tobytes() == expected.tobytes()
    chunks = sum(after[w]["chunks"] - before[w]["chunks"] for w in after)
    assert chunks == 12
    # the topology was uploaded once per worker, not once per chunk (12 chunks)...
    assert all(count <= 1 for count in shipped(before, after).values()), shipped(before, after)
    assert all(after[w]["topologies"] >= 1 for w in after if after[w]["chunks"] > before[w]["chunks"])
    # ...and not again for a later computation: workers know it by content
    again = cd.vertex_normals(da.from_array(frames[::-1], chunks=(4, -1, -1)), topology).compute()
    assert again.tobytes() == serial(frames[::-1], topology).tobytes()
    assert set(shipped(after, counts(client)).values()) == {0}


def test_grids_and_heightfields_on_two_workers(client):
    rng = np.random.default_rng(1)
    grid = clnormals.Grid((30, 40), wrap=(False, True))
    points = rng.standard_normal((16, 30, 40, 3)).astype(np.float32)
    heights_grid = clnormals.Grid((30, 40), spacing=(0.1, 0.2))
    heights = rng.standard_normal((16, 30, 40))
    for frames, shape in ((points, grid), (heights, heights_grid)):
        result = cd.grid_normals(da.from_array(frames, chunks=(3, -1, -1, -1)[: frames.ndim]), shape).compute()
        assert result.tobytes() == serial(frames, shape).tobytes()


def test_frames_chunked_along_vertices_are_rechunked_with_a_warning(client):
    frames, topology = deforming(8, subdivisions=2)
    with pytest.warns(cd.RechunkWarning, match="rechunked to whole frames"):
        lazy = cd.vertex_normals(da.from_array(frames, chunks=(2, 100, 3)), topology)
    assert lazy.compute().tobytes() == serial(frames, topology).tobytes()


@pytest.mark.parametrize(
    ("frames", "error", "message"),
    [
        (np.zeros((2, 162, 3), np.float32), TypeError, "dask.array.Array"),
        (da.zeros((2, 161, 3), dtype=np.float32), ValueError, r"shape \(T, 162, 3\)"),
        (da.zeros((2, 162, 3), dtype=np.int32), TypeError, "float32 or float64"),
    ],
)
def test_bad_frames_are_refused(frames, error, message):
    _, topology = deforming(1, subdivisions=2)
    with pytest.raises(error, match=message):
        cd.vertex_normals(frames, topology)


def test_a_killed_worker_loses_nothing(client):
    frames, topology = deforming(240, subdivisions=4, seed=3)
    expected = serial(frames, topology)
    future = client.compute(cd.vertex_normals(da.from_array(frames, chunks=(2, -1, -1)), topology))
    deadline = time.monotonic() + 60
    while not any(counts(client)[w]["chunks"] for w in counts(client)) and time.monotonic() < deadline:
        time.sleep(0.05)  # wait until chunks are being computed
    victim = sorted(client.run(os.getpid).items())[0][1]
    assert not future.done(), "the computation finished before the worker could be killed"
    os.kill(victim, signal.SIGKILL)  # the worker process dies at once; its nanny starts another
    result = future.result(timeout=180)
    assert result.tobytes() == expected.tobytes()


def test_zarr_in_and_out_in_bounded_memory(tmp_path):
    zarr = pytest.importorskip("zarr")
    frames, topology = deforming(480, subdivisions=4, seed=4)  # 480 x 2562 x 3 float32 = 14.8 MB, 60 chunks
    store = zarr.open_array(str(tmp_path / "frames.zarr"), mode="w", shape=frames.shape, chunks=(8, -1, -1), dtype="f4")
    store[:] = frames
    del store
    lazy = cd.vertex_normals(da.from_zarr(str(tmp_path / "frames.zarr")), topology)
    cd.vertex_normals(da.from_array(frames[:8], chunks=(8, -1, -1)), topology).compute(scheduler="synchronous")  # warm
    tracemalloc.start()
    with dask.config.set(scheduler="synchronous"):  # in this process, where tracemalloc sees it
        lazy.to_zarr(str(tmp_path / "normals.zarr"))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < frames.nbytes / 5, f"peak {peak / 1e6:.1f} MB for {frames.nbytes / 1e6:.1f} MB of frames"
    written = zarr.open_array(str(tmp_path / "normals.zarr"), mode="r")[:]
    assert written.tobytes() == serial(frames, topology).tobytes()


def batch(tmp_path, n: int):
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(n):
        trimesh.creation.icosphere(2 + i % 2).export(folder / f"mesh{i}.obj")
    (folder / "corrupt.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 9\nend_header\n1 2")
    return sorted(folder.iterdir())


def test_convert_files_reports_every_file(client, tmp_path):
    paths = batch(tmp_path, 5)
    reports = cd.convert_files(paths, tmp_path / "out", client=client, progress=False, crease=30.0)
    assert [report.source for report in reports] == [str(path) for path in paths]
    bad = [report for report in reports if not report.ok]
    assert len(bad) == 1 and "corrupt.ply" in bad[0].error and len(bad[0].error.splitlines()) == 1
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == [f"mesh{i}.obj" for i in range(5)]
    # the same conversion as the command's, file for file
    mesh0 = tmp_path / "in" / "mesh0.obj"
    here = cd.convert_files([mesh0], tmp_path / "here", client=None, progress=False, crease=30.0)
    assert here[0].ok
    assert (tmp_path / "here" / "mesh0.obj").read_bytes() == (tmp_path / "out" / "mesh0.obj").read_bytes()


def test_the_command_on_two_local_workers(tmp_path, capsys):
    from clnormals import cli

    batch(tmp_path, 3)
    code = cli.main([str(tmp_path / "in"), "-o", str(tmp_path / "out"), "--workers", "2"])
    out, err = capsys.readouterr()
    assert code == 1 and "3 of 4 files written" in out and "on 2 Dask workers" in out, err
    assert "corrupt.ply" in err and "Traceback" not in out + err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["mesh0.obj", "mesh1.obj", "mesh2.obj"]


def test_the_command_on_a_running_cluster(client, tmp_path, capsys):
    from clnormals import cli

    batch(tmp_path, 2)
    code = cli.main([str(tmp_path / "in"), "-o", str(tmp_path / "out"), "--scheduler", client.scheduler.address])
    out, err = capsys.readouterr()
    assert code == 1 and "2 of 3 files written" in out and "on 2 Dask workers" in out, err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["mesh0.obj", "mesh1.obj"]
    # the cluster is the caller's: still up after the command
    assert len(client.scheduler_info()["workers"]) == 2
    code = cli.main([str(tmp_path / "in"), "-o", str(tmp_path / "out2"), "--scheduler", "tcp://127.0.0.1:1"])
    _, err = capsys.readouterr()
    assert code == 1 and "cannot reach the Dask scheduler" in err and "Traceback" not in err
