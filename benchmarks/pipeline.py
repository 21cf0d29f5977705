"""Benchmark: normals of a deforming mesh, frame after frame.

    python benchmarks/pipeline.py [--sizes bunny-sub2 bunny-sub3] [--frames 100] [--out DIR]

For each mesh, 100 frames of a twisting, bulging bunny whose positions the
host computes with numpy each frame (real per-frame work, comparable to the
kernel time), normals back to host numpy:

* synchronous: compute the frame, then ``pipe.compute`` (or the one-call
  ``vertex_normals``) and wait;
* ``NormalsPipeline.map``: the next frame is computed while this one's
  kernels run;
* the same two without host work (frames computed beforehand): the
  normals' own throughput;
* the same with ``method="fused"`` (the per-vertex layout the cluster
  layout replaced), single calls and ``map``: what the cluster layout gains
  in a pipeline against what it gains in one call, in the same run;
* the mesh renumbered once by ``reorder_mesh``, where ``"auto"`` takes the
  one-ring kernel from 2**18 vertices, single calls and ``map``, against
  ``method="clusters"`` on the same mesh;
* the numpy reference and trimesh, recomputed per frame (a few frames).

Frames/s are medians over --reps runs.  Writes ``pipeline.json`` and
``pipeline_timeline.png`` (one map run: host work vs device commands) to
--out (default benchmarks/results/).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import pyopencl as cl
import trimesh

import clnormals
from clnormals.backends import numpy as specification
from clnormals.backends.opencl import buffers as opencl_buffers
from clnormals.backends.opencl import default_queue

try:  # the script runs from anywhere
    from benchmarks.common import STANDARD_SIZES, interleaved_seconds, machine, standard_mesh
except ImportError:
    from common import STANDARD_SIZES, interleaved_seconds, machine, standard_mesh


FUSED = "method='fused': "
RENUMBERED = "after reorder_mesh: "


class Deformation:
    """Frame t of a twisting, bulging, rippling mesh: ``base + a(t) twist +
    b(t) bulge + c(t) ripple`` with the three fields computed once, so that
    the per-frame host work (five passes over the positions with numpy) is
    comparable to the normals' kernel time here."""

    def __init__(self, base: np.ndarray):
        self.base = base
        y = base[:, 1]
        height = (y - y.min()) / np.ptp(y)
        angle = 0.8 * height
        twisted = np.column_stack(
            [
                np.cos(angle) * base[:, 0] - np.sin(angle) * base[:, 2],
                y,
                np.sin(angle) * base[:, 0] + np.cos(angle) * base[:, 2],
            ]
        )
        self.twist = (twisted - base).astype(np.float32)
        centre = base.mean(axis=0)
        self.bulge = (0.15 * (base - centre) * np.sin(np.pi * height)[:, None]).astype(np.float32)

        radial = (base - centre) / np.linalg.norm(base - centre, axis=1)[:, None]
        self.ripple = (0.01 * np.ptp(base) * np.sin(8.0 * height)[:, None] * radial).astype(np.float32)

    def __call__(self, t: int) -> np.ndarray:
        frame = self.base + np.float32(np.sin(0.1 * t)) * self.twist
        frame += np.float32(np.sin(0.23 * t)) * self.bulge
        frame += np.float32(np.sin(0.5 * t)) * self.ripple
        return frame


def interleaved_fps(cases: dict, reps: int) -> dict:
    """Frames/s of each case, ``{name: (run, n_frames, reps)}``, timed in
    interleaved rounds (common.interleaved_seconds)."""
    seconds = interleaved_seconds(
        {name: (lambda r=run, n=n_frames: r(n), case_reps) for name, (run, n_frames, case_reps) in cases.items()},
        reps,
        warm_ups={name: lambda r=run, n=n_frames: r(min(n, 5)) for name, (run, n_frames, _) in cases.items()},
    )
    result = {}
    for name, (_, n_frames, _) in cases.items():
        rates = [n_frames / s for s in seconds[name]]
        result[name] = {
            "median_fps": statistics.median(rates),
            "best_fps": max(rates),
            "reps": len(rates),
            "frames": n_frames,
        }
    return result


def timeline(deform, topology, n_frames: int, path: Path, copy: bool = True) -> dict:
    """One map run on a profiling queue: host intervals and device commands."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed (pip install clnormals[bench]): no timeline")
        return {}
    context = default_queue().context
    queue = cl.CommandQueue(context, properties=cl.command_queue_properties.PROFILING_ENABLE)
    launches = []
    original_launch = opencl_buffers.launch

    def recording_launch(kernel, *args, **kwargs):
        event = original_launch(kernel, *args, **kwargs)
        launches.append((kernel.function_name, event))
        return event

    host = []  # (label, start, end) in perf_counter seconds
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        marker = cl.enqueue_marker(queue)
        marker.wait()
        offset = time.perf_counter() - marker.profile.end * 1e-9  # device clock -> host clock (approximate)

        def frames():
            for t in range(n_frames):
                t0 = time.perf_counter()
                frame = deform(t)
                host.append(("host: next frame (numpy)", t0, time.perf_counter()))
                yield frame

        submit, result = pipe.submit, clnormals.PendingNormals.result

        def timed_submit(*args, **kwargs):
            t0 = time.perf_counter()
            pending = submit(*args, **kwargs)
            host.append(("host: submit (copy, checks)", t0, time.perf_counter()))
            return pending

        def timed_result(self):
            t0 = time.perf_counter()
            value = result(self)
            host.append(("host: wait for result", t0, time.perf_counter()))
            return value

        pipe.submit = timed_submit
        clnormals.PendingNormals.result = timed_result
        opencl_buffers.launch = recording_launch
        try:
            for _ in pipe.map(frames(), copy=copy):
                pass
        finally:
            opencl_buffers.launch = original_launch
            clnormals.PendingNormals.result = result
    start = min(s for _, s, _ in host)
    lanes = {"host: next frame (numpy)": 3, "host: submit (copy, checks)": 2, "host: wait for result": 1}
    colors = {3: "tab:blue", 2: "tab:green", 1: "tab:gray"}
    figure, axes = plt.subplots(figsize=(11, 3.2))
    for label, s, e in host:
        axes.barh(lanes[label], 1e3 * (e - s), left=1e3 * (s - start), color=colors[lanes[label]])
    device_busy = 0.0
    for _, event in launches:
        s = event.profile.start * 1e-9 + offset
        e = event.profile.end * 1e-9 + offset
        device_busy += e - s
        axes.barh(0, 1e3 * (e - s), left=1e3 * (s - start), color="tab:orange", edgecolor="k", linewidth=0.3)
    end = max(e for _, _, e in host)
    axes.set_yticks([*lanes.values(), 0], [*lanes.keys(), "device: kernels"])
    axes.set_xlabel("ms")
    axes.set_title(
        f"NormalsPipeline.map(copy={copy}), {topology.n_vertices:,} vertices: "
        f"{n_frames} frames in {1e3 * (end - start):.0f} ms"
    )
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    print(f"wrote {path}")
    per_lane = {label: sum(e - s for name, s, e in host if name == label) for label in lanes}
    return {"wall_s": end - start, "device_kernel_s": device_busy, "frames": n_frames, **per_lane}


def bench_mesh(name: str, n_frames: int, reps: int, out: Path) -> dict:
    label, vertices64, faces = standard_mesh(name)
    base = vertices64.astype(np.float32)
    deform = Deformation(base)
    topology = clnormals.Topology(faces, len(base))
    queue = default_queue()
    clnormals.vertex_normals(base, topology, queue=queue)  # builds the slot layout and the program
    result = {"mesh": label, "vertices": len(base), "faces": len(faces), "rows": []}
    print(f"\n## {label}: V = {len(base):,}, F = {len(faces):,}, {n_frames} frames", flush=True)

    t0 = time.perf_counter()
    for t in range(10):
        deform(t)
    host_ms = 1e3 * (time.perf_counter() - t0) / 10
    t0 = time.perf_counter()
    for _ in range(10):
        clnormals.vertex_normals(base, topology, queue=queue)
    normals_ms = 1e3 * (time.perf_counter() - t0) / 10
    result["host_work_ms"], result["normals_call_ms"] = host_ms, normals_ms
    print(f"  host work per frame {host_ms:.1f} ms; one vertex_normals call {normals_ms:.1f} ms")

    pipe = clnormals.NormalsPipeline(topology, queue=queue)
    precomputed = [deform(t) for t in range(n_frames)]

    def synchronous(n):
        for t in range(n):
            pipe.compute(deform(t))

    def synchronous_api(n):
        for t in range(n):
            clnormals.vertex_normals(deform(t), topology, queue=queue)

    def pipelined(n):
        for _ in pipe.map(deform(t) for t in range(n)):
            pass

    def pipelined_no_copy(n):
        for _ in pipe.map((deform(t) for t in range(n)), copy=False):
            pass

    def synchronous_precomputed(n):
        for t in range(n):
            clnormals.vertex_normals(precomputed[t], topology, queue=queue)

    def pipelined_precomputed(n):
        for _ in pipe.map(precomputed[:n]):
            pass

    fused_pipe = clnormals.NormalsPipeline(topology, method="fused", queue=queue)

    def fused_pipelined(n):
        for _ in fused_pipe.map(deform(t) for t in range(n)):
            pass

    def fused_synchronous_precomputed(n):
        for t in range(n):
            clnormals.vertex_normals(precomputed[t], topology, queue=queue, method="fused")

    def fused_pipelined_precomputed(n):
        for _ in fused_pipe.map(precomputed[:n]):
            pass

    corner_pipe = clnormals.NormalsPipeline(topology, crease_angle=30.0, queue=queue)

    # the mesh renumbered once by reorder_mesh: "auto" takes the one-ring kernel there from 2**18
    # vertices (area weighting), against the cluster layout on the same mesh, per call and in map
    _, renumbered_faces, order = clnormals.reorder_mesh(base, faces)
    renumbered_topology = clnormals.Topology(renumbered_faces, len(base))
    renumbered = [np.ascontiguousarray(frame[order]) for frame in precomputed]
    renumbered_pipe = clnormals.NormalsPipeline(renumbered_topology, queue=queue)
    renumbered_clusters_pipe = clnormals.NormalsPipeline(renumbered_topology, method="clusters", queue=queue)

    def renumbered_synchronous(n, method="auto"):
        for t in range(n):
            clnormals.vertex_normals(renumbered[t], renumbered_topology, queue=queue, method=method)

    def renumbered_pipelined(n, pipe=renumbered_pipe):
        for _ in pipe.map(renumbered[:n]):
            pass

    def corners_pipelined_precomputed(n):
        for _ in corner_pipe.map(precomputed[:n]):
            pass

    mesh = trimesh.Trimesh(base, faces, process=False)

    def trimesh_recomputed(n):
        for t in range(n):
            mesh.vertices = deform(t)
            mesh.vertex_normals  # noqa: B018 -- recomputed after the vertices changed

    def numpy_reference(n):
        for t in range(n):
            specification.vertex_normals(deform(t), faces, "area")

    slow_frames = max(2, min(n_frames, int(3e6 // len(base))))
    cases = {
        "synchronous: host work, then pipe.compute (waits)": (synchronous, n_frames),
        "synchronous: host work, then vertex_normals": (synchronous_api, n_frames),
        "NormalsPipeline.map: host work overlapped": (pipelined, n_frames),
        "NormalsPipeline.map(copy=False): host work overlapped": (pipelined_no_copy, n_frames),
        "synchronous, frames precomputed (normals only)": (synchronous_precomputed, n_frames),
        "NormalsPipeline.map, frames precomputed (normals only)": (pipelined_precomputed, n_frames),
        "NormalsPipeline.map, corner normals 30 deg, precomputed": (corners_pipelined_precomputed, n_frames),
        FUSED + "NormalsPipeline.map: host work overlapped": (fused_pipelined, n_frames),
        FUSED + "synchronous, frames precomputed (normals only)": (fused_synchronous_precomputed, n_frames),
        FUSED + "NormalsPipeline.map, frames precomputed (normals only)": (fused_pipelined_precomputed, n_frames),
        RENUMBERED + "synchronous, frames precomputed": (renumbered_synchronous, n_frames),
        RENUMBERED + "NormalsPipeline.map, frames precomputed": (renumbered_pipelined, n_frames),
        RENUMBERED + "method='clusters', synchronous, frames precomputed": (
            lambda n: renumbered_synchronous(n, "clusters"),
            n_frames,
        ),
        RENUMBERED + "method='clusters', NormalsPipeline.map, frames precomputed": (
            lambda n: renumbered_pipelined(n, renumbered_clusters_pipe),
            n_frames,
        ),
        "trimesh vertex_normals recomputed (with host work)": (trimesh_recomputed, slow_frames),
        "numpy reference (with host work)": (numpy_reference, slow_frames),
    }
    measured = interleaved_fps(
        {case: (run, frames, reps if frames == n_frames else 1) for case, (run, frames) in cases.items()}, reps
    )
    for case, rate in measured.items():
        result["rows"].append({"case": case, **rate})
        print(f"  {case:72s} {rate['median_fps']:8.2f} frames/s (best {rate['best_fps']:.2f}, {rate['frames']} frames)")
    for finished in (pipe, fused_pipe, corner_pipe, renumbered_pipe, renumbered_clusters_pipe):
        finished.close()
    rate = {row["case"]: row["median_fps"] for row in result["rows"]}
    sync = rate["synchronous: host work, then pipe.compute (waits)"]
    sync_api = rate["synchronous: host work, then vertex_normals"]
    for case in ("NormalsPipeline.map: host work overlapped", "NormalsPipeline.map(copy=False): host work overlapped"):
        result[f"{case} / pipe.compute"] = rate[case] / sync
        result[f"{case} / vertex_normals"] = rate[case] / sync_api
        print(f"  {case}: {rate[case] / sync:.2f}x pipe.compute loop, {rate[case] / sync_api:.2f}x vertex_normals loop")
    # the cluster layout's gain over the fused one, per call and in the pipeline (same run)
    for case in (
        "synchronous, frames precomputed (normals only)",
        "NormalsPipeline.map, frames precomputed (normals only)",
        "NormalsPipeline.map: host work overlapped",
    ):
        gain = rate[case] / rate[FUSED + case]
        result[f"clusters / fused: {case}"] = gain
        print(f"  clusters over fused, {case}: {gain:.2f}x")
    result["renumbered pipeline method"] = renumbered_pipe.method
    for case in ("synchronous, frames precomputed", "NormalsPipeline.map, frames precomputed"):
        gain = rate[RENUMBERED + case] / rate[RENUMBERED + "method='clusters', " + case]
        result[f"renumbered, auto ({renumbered_pipe.method}) / clusters: {case}"] = gain
        print(f"  renumbered, auto ({renumbered_pipe.method}) over the cluster layout, {case}: {gain:.2f}x")
    result["timeline"] = timeline(deform, topology, 12, out / f"pipeline_timeline_{label}.png")
    result["timeline_no_copy"] = timeline(
        deform, topology, 12, out / f"pipeline_timeline_{label}_no_copy.png", copy=False
    )
    return result


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["bunny-sub2", "bunny-sub3"], choices=list(STANDARD_SIZES))
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = parser.parse_args(argv)
    info = machine()
    print("\n".join(f"{k}: {v}" for k, v in info.items()))
    args.out.mkdir(parents=True, exist_ok=True)
    results = [bench_mesh(name, args.frames, args.reps, args.out) for name in args.sizes]
    (args.out / "pipeline.json").write_text(json.dumps({"machine": info, "results": results}, indent=1))


if __name__ == "__main__":
    main()
