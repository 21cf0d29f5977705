"""The ``clnormals`` command.

clnormals info                 OpenCL platforms and devices, the default and why, versions
clnormals demo [--size N]      normals of a built-in mesh on OpenCL, timed, checked against the reference
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np


def _info(_args) -> int:
    import pyopencl as cl
    import trimesh

    import clnormals
    from clnormals import opencl

    print(
        f"clnormals {clnormals.__version__}, numpy {np.__version__}, pyopencl {cl.VERSION_TEXT}, "
        f"trimesh {trimesh.__version__}, python {sys.version.split()[0]}"
    )
    print(f"kernel folder: {opencl.kernel_dir()}")
    try:
        devices = opencl.all_devices()
        choice = opencl.choose_device()
    except opencl.NoDeviceError as error:
        print(error)
        return 1
    for index, device in enumerate(devices):
        mark = "*" if device == choice.device else " "
        print(
            f"{mark} [{index}] {device.name.strip()} ({cl.device_type.to_string(device.type)}), "
            f"{device.max_compute_units} compute units, {device.global_mem_size / 2**30:.1f} GiB, "
            f"{device.opencl_c_version.strip()}\n      platform: {device.platform.version.strip()}"
        )
    print(f"default device (*): {choice.reason}; $PYOPENCL_CTX overrides it, queue= overrides both")
    return 0


def demo_mesh(size: int):
    """A built-in torus of about ``size`` vertices (``size`` rounded to a grid)."""
    import trimesh

    sections = max(8, int(np.sqrt(size / 3)))
    return trimesh.creation.torus(
        major_radius=1.0, minor_radius=0.35, major_sections=3 * sections, minor_sections=sections
    )


def _median_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def _demo(args) -> int:
    import clnormals
    from clnormals import opencl, reference

    try:
        queue = opencl.default_queue()
    except opencl.NoDeviceError as error:
        print(error)
        return 1
    mesh = demo_mesh(args.size)
    vertices = mesh.vertices.astype(np.float32)
    faces = mesh.faces
    print(f"device: {queue.device.name.strip()} on {queue.device.platform.version.strip()} ({opencl.default_reason()})")
    print(f"mesh: built-in torus, {len(vertices):,} vertices, {len(faces):,} faces")
    start = time.perf_counter()
    topology = clnormals.Topology(faces, len(vertices))
    clnormals.vertex_normals(vertices, topology, queue=queue)
    print(f"one-time: topology + program build + upload {1e3 * (time.perf_counter() - start):.0f} ms")
    print(
        f"{'weighting':9s} {'OpenCL ms':>10s} {'numpy ms':>9s} {'speed-up':>8s} {'max err deg':>12s} "
        f"{'p99 err deg':>12s} {'well-cond.':>10s}"
    )
    failed = False
    for weighting in clnormals.WEIGHTINGS:
        normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)
        opencl_ms = _median_ms(
            lambda w=weighting: clnormals.vertex_normals(vertices, topology, weighting=w, queue=queue), 9
        )
        numpy_ms = _median_ms(lambda w=weighting: reference.vertex_normals(vertices, faces, w), 3)
        check = reference.agreement(normals, vertices, faces, weighting)
        ok = check["max_deg"] <= 0.01 and check["p99_deg"] <= 1e-3 and np.isfinite(normals).all()
        failed |= not ok
        print(
            f"{weighting:9s} {opencl_ms:10.2f} {numpy_ms:9.1f} {numpy_ms / opencl_ms:7.0f}x "
            f"{check['max_deg']:12.2e} {check['p99_deg']:12.2e} {check['well_conditioned']:10,d}"
            f"{'' if ok else '  <-- outside 0.01 deg / p99 1e-3 deg'}"
        )
    print(
        "agreement: OpenCL float32 vs the float64 reference on the same float32 positions, "
        "at vertices with kappa <= 100"
    )
    return 1 if failed else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="clnormals", description="Normals of triangle meshes on OpenCL.")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("info", help="OpenCL platforms, devices, the default device and versions")
    demo = commands.add_parser("demo", help="normals of a built-in mesh, timed and checked against the reference")
    demo.add_argument("--size", type=int, default=200_000, help="approximate vertex count (default 200000)")
    args = parser.parse_args(argv)
    return {"info": _info, "demo": _demo}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
