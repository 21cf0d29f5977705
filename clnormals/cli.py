"""The ``clnormals`` command.

clnormals FILE [-o OUT] [options]        a mesh file in, the same mesh with normals out (and a report)
clnormals FILE... | DIR -o OUTDIR        many files, with a progress bar; bad files are reported, not fatal
clnormals preview FILE -o preview.png    flat, smooth and crease-aware shading side by side
clnormals demo                           the built-in mesh: normals, corner normals, a deforming loop
clnormals info                           OpenCL platforms and devices, the default and why, versions
clnormals bench [--size NAME]            the vertex-normal benchmark at one standard size (from a checkout)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .validate import BACKENDS, RULES, WEIGHTINGS

SUBCOMMANDS = ("info", "demo", "preview", "bench")


def _info(_args) -> int:
    import pyopencl as cl
    import trimesh

    import clnormals
    from clnormals.backends import opencl
    from clnormals.backends.opencl import context, ring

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
    print(f"PoCL worker threads: {context.pocl_affinity_reason}")
    fast = ring.measured_fast_on(choice.device)
    print(
        "one-ring kernel under method='auto' (area and uniform weighting, renumbered meshes of 2**18+ vertices): "
        + ("yes, measured fast on this device" if fast else "no, not measured fast on this device (the cluster layout)")
    )
    return 0


def _median_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def demo_mesh(around: int = 720, along: int = 240):
    """The built-in mesh: a closed cylinder (a grid of ``along`` x ``around``
    vertices, wrapped around, plus two capping fans): smooth sides, flat caps
    and two sharp 90-degree rims.  (V, 3) float32 vertices, (F, 3) faces."""
    import clnormals

    theta = 2 * np.pi * np.arange(around) / around
    height = np.linspace(-1.0, 1.0, along)
    t, h = np.meshgrid(theta, height, indexing="xy")
    sides = np.stack([0.6 * np.cos(t), 0.6 * np.sin(t), h], axis=-1)
    vertices, faces = clnormals.grid_to_mesh(sides, wrap=(False, True))
    n = len(vertices)
    ring = np.arange(around)
    bottom = np.column_stack([np.full(around, n), (ring + 1) % around, ring])
    top = np.column_stack(
        [np.full(around, n + 1), (along - 1) * around + ring, (along - 1) * around + (ring + 1) % around]
    )
    vertices = np.vstack([vertices, [[0, 0, -1.0], [0, 0, 1.0]]]).astype(np.float32)
    return vertices, np.vstack([faces, bottom, top]).astype(np.int64)


def twist(vertices: np.ndarray, t: int) -> np.ndarray:
    """Frame t of the demo's deformation: a twist about z growing with height."""
    angle = 0.6 * np.sin(0.3 * t) * vertices[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    x, y = vertices[:, 0], vertices[:, 1]
    return np.column_stack([c * x - s * y, s * x + c * y, vertices[:, 2]]).astype(np.float32)


def _demo(args) -> int:
    import clnormals
    from clnormals import meshio, metrics
    from clnormals.backends import numpy as specification
    from clnormals.backends import opencl
    from clnormals.preview import preview

    try:
        queue = opencl.default_queue()
    except opencl.NoDeviceError as error:
        print(error)
        return 1
    vertices, faces = demo_mesh()
    out = Path(args.out)
    print(f"device: {queue.device.name.strip()} on {queue.device.platform.version.strip()} ({opencl.default_reason()})")
    print(
        f"mesh: built-in closed cylinder, {len(vertices):,} vertices, {len(faces):,} faces (smooth sides, sharp rims)"
    )
    start = time.perf_counter()
    topology = clnormals.Topology(faces, len(vertices))
    clnormals.vertex_normals(vertices, topology, queue=queue)
    print(f"one-time: topology + program build + upload {1e3 * (time.perf_counter() - start):.0f} ms")
    print(
        f"\n{'normals':24s} {'OpenCL ms':>10s} {'numpy ms':>9s} {'speed-up':>8s} {'max err deg':>12s} "
        f"{'p99 err deg':>12s} {'well-cond.':>10s}"
    )
    failed = False
    for weighting in clnormals.WEIGHTINGS:
        normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)
        opencl_ms = _median_ms(
            lambda w=weighting: clnormals.vertex_normals(vertices, topology, weighting=w, queue=queue), 9
        )
        numpy_ms = _median_ms(lambda w=weighting: specification.vertex_normals(vertices, faces, w), 1)
        check = metrics.agreement(normals, vertices, faces, weighting)
        ok = check["max_deg"] <= 0.01 and check["p99_deg"] <= 1e-3 and np.isfinite(normals).all()
        failed |= not ok
        print(
            f"{'vertex, ' + weighting:24s} {opencl_ms:10.2f} {numpy_ms:9.1f} {numpy_ms / opencl_ms:7.0f}x "
            f"{check['max_deg']:12.2e} {check['p99_deg']:12.2e} {check['well_conditioned']:10,d}"
            f"{'' if ok else '  <-- outside 0.01 deg / p99 1e-3 deg'}"
        )
    corners = clnormals.corner_normals(vertices, topology, crease_angle=30.0, queue=queue)
    opencl_ms = _median_ms(lambda: clnormals.corner_normals(vertices, topology, crease_angle=30.0, queue=queue), 5)
    start = time.perf_counter()
    expected = specification.corner_normals(vertices, faces, 30.0)
    numpy_ms = 1e3 * (time.perf_counter() - start)
    error = metrics.angles_deg(corners.reshape(-1, 3), expected.reshape(-1, 3))
    ok = error.max() <= 0.01 and np.isfinite(corners).all()
    failed |= not ok
    print(
        f"{'corner, 30 deg, cone':24s} {opencl_ms:10.2f} {numpy_ms:9.1f} {numpy_ms / opencl_ms:7.0f}x "
        f"{error.max():12.2e} {np.percentile(error, 99):12.2e} {error.size:10,d}{'' if ok else '  <-- outside'}"
    )
    print("agreement: OpenCL float32 vs the float64 specification on the same float32 positions (vertex: kappa <= 100)")
    frames = [twist(vertices, t) for t in range(30)]
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        start = time.perf_counter()
        results = list(pipe.map(frames, copy=False))
        seconds = time.perf_counter() - start
    worst = max(metrics.agreement(results[t], frames[t], faces, "area")["max_deg"] for t in (0, 10, 29))
    failed |= worst > 0.01
    print(
        f"\ndeforming loop (twist), NormalsPipeline.map: {len(frames)} frames in {1e3 * seconds:.0f} ms, "
        f"{len(frames) / seconds:.0f} frames/s; frames 0, 10, 29 vs the reference: max {worst:.2e} deg"
    )
    out.mkdir(parents=True, exist_ok=True)
    # the picture uses a coarse version of the shape, twisted, so that flat facets show
    coarse_vertices, coarse_faces = demo_mesh(around=40, along=10)
    meshio.save_image(preview(twist(coarse_vertices, 5), coarse_faces, queue=queue), out / "preview.png")
    split_vertices, split_normals, split_faces, _ = clnormals.split_vertices(vertices, faces, corners)
    meshio.save(out / "cylinder.obj", split_vertices, split_faces, split_normals)
    print(f"wrote {out / 'preview.png'} and {out / 'cylinder.obj'} ({len(split_vertices):,} vertices after splitting)")
    return 1 if failed else 0


def _queue_for(device_index: int | None):
    """A queue on device N of ``clnormals info``'s list, or None (default)."""
    if device_index is None:
        return None
    import pyopencl as cl

    from clnormals.backends import opencl

    devices = opencl.all_devices()
    if not 0 <= device_index < len(devices):
        raise SystemExit(
            f"clnormals: error: --device {device_index}: there are {len(devices)} devices (see clnormals info)"
        )
    return cl.CommandQueue(cl.Context([devices[device_index]]))


def _inputs(paths: list[str]) -> tuple[list[Path], list[str]]:
    """Files named, and the readable files of folders named (sorted); and a
    line for each folder that cannot be listed."""
    from clnormals import meshio

    found, failures = [], []
    for name in paths:
        path = Path(name)
        if path.is_dir():
            try:
                files = sorted(p for p in path.iterdir() if p.suffix.lower() in meshio.READABLE and p.is_file())
            except OSError as error:
                failures.append(f"{path}: cannot list the folder: {meshio.describe(error)}")
                continue
            if not files:
                failures.append(f"{path}: no mesh files in the folder (readable: {', '.join(meshio.READABLE)})")
            found += files
        else:
            found.append(path)
    return found, failures


class Terminated(BaseException):
    """SIGTERM, raised in the main thread like KeyboardInterrupt for SIGINT."""


def _raise_terminated(signum, frame):
    raise Terminated


EXIT_INTERRUPTED = {KeyboardInterrupt: 130, Terminated: 143}
"""128 + the signal's number, as a shell reports a process stopped by it."""


def _convert(argv) -> int:
    from clnormals import meshio
    from clnormals.convert import Options, convert, failure_line

    parser = argparse.ArgumentParser(
        prog="clnormals",
        description="Compute the normals of mesh files (OBJ, PLY, STL, OFF, GLB/GLTF) and write the meshes with them "
        f"(OBJ vn, PLY nx ny nz, glTF NORMAL). Other commands: {', '.join(SUBCOMMANDS)} (clnormals COMMAND -h).",
    )
    parser.add_argument("inputs", nargs="+", metavar="FILE", help="mesh files, or folders of them")
    parser.add_argument("-o", "--output", help="output file (one input) or folder (several); default: NAME_normals.EXT")
    parser.add_argument("--weighting", default="area", choices=WEIGHTINGS)
    parser.add_argument("--crease", type=float, metavar="DEG", help="crease-aware corner normals (vertices split)")
    parser.add_argument("--rule", default="cone", choices=RULES, help="crease rule (with --crease)")
    parser.add_argument("--weld", type=float, metavar="TOL", help="merge points within TOL x bbox diagonal first")
    parser.add_argument("--backend", default="opencl", choices=BACKENDS)
    parser.add_argument("--device", type=int, metavar="N", help="OpenCL device N of clnormals info")
    parser.add_argument("--overwrite", action="store_true", help="allow writing over an input file")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run the batch on this Dask cluster (clnormals[dask])")
    parser.add_argument("--workers", type=int, metavar="N", help="run the batch on N local Dask worker processes")
    parser.add_argument("--frames", metavar="A:B", help="USD: only the time samples from A to B (inclusive)")
    parser.add_argument("--subdivided", action="store_true", help="USD: also meshes marked for subdivision")
    args = parser.parse_args(argv)
    if any(Path(name).suffix.lower() in USD_SUFFIXES for name in args.inputs):
        if len(args.inputs) != 1:
            parser.error("a USD file is converted on its own: give one input")
        return _convert_usd(args, parser)
    if args.scheduler or args.workers is not None:
        if not args.output:
            parser.error("--scheduler and --workers need -o OUTDIR")
        if args.workers is not None and args.workers < 1:
            parser.error("--workers needs N >= 1")
        return _convert_on_dask(args)
    options = Options(args.weighting, args.crease, args.rule, args.weld, args.backend, _queue_for(args.device))
    inputs, failures = _inputs(args.inputs)
    batch = len(inputs) + len(failures) != 1 or Path(args.inputs[0]).is_dir()
    if batch and not args.output:
        parser.error("several inputs need -o OUTDIR")
    # one input and -o naming an existing folder: the file goes into it
    into_folder = batch or (args.output is not None and Path(args.output).is_dir())

    def target_of(source: Path) -> Path:
        if into_folder:
            return Path(args.output) / (source.stem + meshio.output_suffix(source))
        if args.output:
            return Path(args.output)
        return source.with_name(source.stem + "_normals" + meshio.output_suffix(source))

    for failure in failures:
        _write(f"error: {failure}", batch)
    done = written = 0
    progress = _progress(inputs) if batch and inputs else inputs
    try:
        for source in progress:
            try:
                target = target_of(source)
                if target.resolve() == source.resolve() and not args.overwrite:
                    raise meshio.MeshFileError(f"{source}: refusing to overwrite the input (pass --overwrite)")
                report = convert(source, target, options)
            except Exception as error:  # any failure of one file is reported in one line, and the batch goes on
                done += 1
                failures.append(failure_line(source, error))
                _write(f"error: {failures[-1]}", batch)
                continue
            done += 1
            written += 1
            for line in report.lines() if not batch else report.lines()[:1]:
                _write(line, batch)
    except (KeyboardInterrupt, Terminated) as stop:
        if hasattr(progress, "close"):
            progress.close()
        print(f"interrupted after {done} of {len(inputs)} files", file=sys.stderr)
        return EXIT_INTERRUPTED[type(stop)]
    if batch:
        _summary(written, len(inputs), args.output, failures)
    return 1 if failures else 0


def _summary(written: int, total: int, output, failures: list[str]) -> None:
    """A batch's last lines: how many files were written, then each failure."""
    print(f"{written} of {total} files written to {output}")
    for failure in failures:
        print(f"  failed: {failure}")


USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")


def _convert_usd(args, parser) -> int:
    """Normals at every time sample of a USD file's meshes (clnormals.usd)."""
    from clnormals.convert import failure_line

    source = Path(args.inputs[0])
    time_range = None
    if args.frames:
        try:
            first, last = (float(part) for part in args.frames.split(":"))
        except ValueError:
            parser.error(f"--frames needs A:B (two time codes); found {args.frames!r}")
        time_range = (first, last)
    suffix = ".usdc" if source.suffix.lower() == ".usdz" else source.suffix
    target = Path(args.output) if args.output else source.with_name(source.stem + "_normals" + suffix)
    if target.is_dir():
        target = target / (source.stem + suffix)
    try:
        from clnormals import usd
    except ImportError:
        print("error: USD files need usd-core: pip install 'clnormals[usd]'", file=sys.stderr)
        return 1
    try:
        report = usd.add_normals(
            source,
            target,
            weighting=args.weighting,
            crease_angle=args.crease,
            rule=args.rule,
            time_range=time_range,
            subdivided=args.subdivided,
            overwrite=args.overwrite,
            progress=True,
            queue=_queue_for(args.device),
        )
    except Exception as error:
        print(f"error: {failure_line(source, error)}", file=sys.stderr)
        return 1
    print(f"{source}: wrote {target}")
    for line in report.lines():
        print(line)
    return 0 if any(prim.samples for prim in report.prims) else 1


def _convert_on_dask(args) -> int:
    """The batch as Dask tasks, one file each (clnormals.dask.convert_files),
    on the cluster at ``--scheduler`` or on ``--workers`` local processes."""
    try:
        from distributed import Client, LocalCluster

        from clnormals.dask import convert_files
    except ImportError:
        print("error: --scheduler and --workers need Dask: pip install 'clnormals[dask]'", file=sys.stderr)
        return 1
    inputs, failures = _inputs(args.inputs)
    for failure in failures:
        print(f"error: {failure}", file=sys.stderr)
    options = {"weighting": args.weighting, "crease": args.crease, "rule": args.rule, "weld": args.weld}
    cluster = None
    try:
        if args.scheduler:
            client = Client(args.scheduler, timeout="10s")
        else:
            cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0")
            client = Client(cluster)
    except OSError as error:
        print(f"error: cannot reach the Dask scheduler {args.scheduler}: {error}", file=sys.stderr)
        return 1
    try:
        with client:
            workers = len(client.scheduler_info()["workers"])
            print(f"{len(inputs)} files on {workers} Dask workers ({client.scheduler.address})")
            reports = convert_files(
                inputs, args.output, client=client, device=args.device, backend=args.backend, **options
            )
    except (KeyboardInterrupt, Terminated) as stop:
        print(f"interrupted; files already written stay in {args.output}", file=sys.stderr)
        return EXIT_INTERRUPTED[type(stop)]
    finally:
        if cluster is not None:
            cluster.close()
    for report in reports:
        print(report.lines[0] if report.ok else f"error: {report.error}", file=sys.stdout if report.ok else sys.stderr)
    failures += [report.error for report in reports if not report.ok]
    _summary(sum(report.ok for report in reports), len(inputs), args.output, failures)
    return 1 if failures else 0


def _progress(items):
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is a dependency; without it, no bar
        return items
    return tqdm(items, unit="file", file=sys.stderr)


def _write(line: str, batch: bool) -> None:
    if batch:
        try:
            from tqdm import tqdm

            tqdm.write(line, file=sys.stderr if line.startswith("error:") else sys.stdout)
            return
        except ImportError:
            pass
    print(line, file=sys.stderr if line.startswith("error:") else sys.stdout)


def _preview(args) -> int:
    from clnormals import meshio
    from clnormals.convert import failure_line
    from clnormals.preview import preview
    from clnormals.weld import weld

    try:
        loaded = meshio.load(args.file)
        vertices, faces = loaded.vertices, loaded.faces
        if loaded.soup:
            points, index = weld(vertices)
            vertices, faces = points, index[faces]
        image = preview(
            vertices, faces, crease_angle=args.crease, weighting=args.weighting, rule=args.rule, size=args.size
        )
    except Exception as error:
        print(f"error: {failure_line(Path(args.file), error)}", file=sys.stderr)
        return 1
    try:
        meshio.save_image(image, args.output)
    except meshio.MeshFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {args.output} ({image.size[0]} x {image.size[1]}: flat, smooth, crease {args.crease:g} deg)")
    return 0


def _bench(args) -> int:
    import runpy

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "vertex_normals.py"
    if not script.is_file():
        print("error: clnormals bench runs benchmarks/vertex_normals.py from a checkout (pip install -e .)")
        return 1
    sys.argv = [str(script), "--sizes", args.size]
    runpy.run_path(str(script), run_name="__main__")
    return 0


def main(argv=None) -> int:
    """Run the command; returns its exit code.  No input, output path or
    signal makes it print a traceback: a failure is one line on stderr
    (exit 1), SIGINT / SIGTERM stop it cleanly (130 / 143), and a closed
    stdout (``clnormals ... | head``) ends it quietly."""
    import signal

    previous = signal.signal(signal.SIGTERM, _raise_terminated) if _main_thread() else None
    try:
        return _main(sys.argv[1:] if argv is None else list(argv))
    except (KeyboardInterrupt, Terminated) as stop:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED[type(stop)]
    except BrokenPipeError:
        # the reader went away: say nothing more (Python would complain again at exit)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports it
    except Exception as error:  # a bug of ours or of a library: still one line
        from clnormals import meshio

        print(f"clnormals: error: {type(error).__name__}: {meshio.describe(error)}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def run() -> None:
    """The process entry (the ``clnormals`` script and ``python -m
    clnormals``): ``main()``, then exit with its code.  Two settings of the
    process, each measured on the command with one 35k-vertex file (~1.5 s):

    - glibc keeps freed memory for reuse (``_keep_freed_memory``): ~30 ms.
    - Before the interpreter's teardown, the garbage collector is told to
      leave every object the run made alone (``gc.freeze``).  Teardown
      otherwise walks the objects of every module imported (trimesh, scipy,
      pyopencl): ~170-280 ms here, against ~40 ms frozen.  Files are closed
      and atexit handlers run as before; only cyclic garbage left at exit is
      not collected, and the process's memory goes back to the system anyway.

    ``main()`` itself, called in-process, changes neither."""
    import gc

    _keep_freed_memory()
    code = main()
    gc.freeze()
    sys.exit(code)


def _keep_freed_memory() -> None:
    """glibc only: serve allocations under 64 MiB from the heap and keep up to
    512 MiB of freed heap for reuse, instead of one fresh ``mmap`` (page
    faults) and ``munmap`` per large numpy temporary (``diagnose`` on the
    bunny in a new process: ~44 ms, ~20 with this).  Peak memory is the same;
    elsewhere (no glibc) nothing changes."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
        libc.mallopt(m_trim_threshold, 512 << 20)
        libc.mallopt(m_mmap_threshold, 64 << 20)
    except (OSError, AttributeError):  # another C library
        pass


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _main(argv: list[str]) -> int:
    if not argv or argv[0] not in SUBCOMMANDS:
        return _convert(argv)
    parser = argparse.ArgumentParser(prog="clnormals", description="Normals of triangle meshes on OpenCL.")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("info", help="OpenCL platforms, devices, the default device and versions")
    demo = commands.add_parser("demo", help="the built-in mesh: normals, corner normals, a deforming loop, a preview")
    demo.add_argument("--out", default="clnormals-demo", help="folder for preview.png and cylinder.obj")
    view = commands.add_parser("preview", help="flat, smooth and crease-aware shading side by side, as PNG")
    view.add_argument("file")
    view.add_argument("-o", "--output", default="preview.png")
    view.add_argument("--crease", type=float, default=30.0, metavar="DEG")
    view.add_argument("--weighting", default="area", choices=WEIGHTINGS)
    view.add_argument("--rule", default="cone", choices=RULES)
    view.add_argument("--size", type=int, default=400, help="panel size in pixels")
    bench = commands.add_parser("bench", help="the vertex-normal benchmark at one standard size")
    bench.add_argument("--size", default="bunny", choices=("bunny", "bunny-sub2", "bunny-sub3", "bunny-sub4"))
    args = parser.parse_args(argv)
    return {"info": _info, "demo": _demo, "preview": _preview, "bench": _bench}[args.command](args)


if __name__ == "__main__":
    run()
