"""Kernel sources, program builds and kernel objects, each made once.

Programs are cached per (context, file, generated prefix, defines), and
their binaries across processes (``cache_dir``); their
kernels are taken from ``program.all_kernels()`` once, so a caller names only
the kernel it wants.  ``clnormals.h`` is prepended to each source rather than
reached through ``-I``, so a build never depends on an include path and any
cache keyed on the source text also covers the header.
"""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path

import pyopencl as cl

HEADER = "clnormals.h"


class KernelBuildError(RuntimeError):
    """An OpenCL program failed to build; the message holds the build log."""


def kernel_dir() -> Path:
    """Folder of the .cl sources: $CLNORMALS_KERNEL_DIR, the installed
    package's kernels/, or the checkout's kernels/ (``pip install -e .``)."""
    package = Path(__file__).resolve().parents[2]  # clnormals/: importlib.resources' lookup cost ~6 ms a process
    candidates = [
        os.environ.get("CLNORMALS_KERNEL_DIR"),
        str(package / "kernels"),
        str(package.parent / "kernels"),
    ]
    for candidate in candidates:
        if candidate and (Path(candidate) / HEADER).is_file():
            return Path(candidate)
    raise FileNotFoundError(f"clnormals kernels not found; tried {[c for c in candidates if c]}")


def _source(filename: str, prefix: str = "") -> str:
    folder = kernel_dir()
    header = (folder / HEADER).read_text()
    body = (folder / filename).read_text()
    generated = f'{prefix}\n#line 1 "{filename}"\n' if prefix else f'#line 1 "{filename}"\n'
    return f"{header}\n{generated}{body}"


def _options(defines: dict[str, int]) -> list[str]:
    return [f"-D{name}={int(value)}" for name, value in sorted(defines.items())]


_lock = threading.Lock()
_programs: dict[tuple, dict[str, cl.Kernel]] = {}


def cache_dir() -> Path | None:
    """Where program binaries are kept across processes:
    $CLNORMALS_CACHE_DIR, else $XDG_CACHE_HOME/clnormals (~/.cache/clnormals);
    None when $CLNORMALS_CACHE_DIR is "" (no cache across processes)."""
    folder = os.environ.get("CLNORMALS_CACHE_DIR")
    if folder == "":
        return None
    if folder is None:
        folder = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "clnormals"
    return Path(folder) / "programs"


def _binary_path(context: cl.Context, source: str, options: list[str]) -> Path | None:
    """The cache file of this program on this context's one device (None
    for a context of several devices, or with the cache off).  The key
    covers the source (header included), the options, and the device, its
    driver and platform versions, so a driver update rebuilds."""
    folder = cache_dir()
    if folder is None or len(context.devices) != 1:
        return None
    device = context.devices[0]
    identity = [device.name, device.version, device.driver_version, device.platform.name, device.platform.version]
    digest = hashlib.sha256("\0".join([source, *options, *identity, cl.VERSION_TEXT]).encode()).hexdigest()
    return folder / f"{digest}.bin"


def _build(context: cl.Context, source: str, options: list[str]) -> cl.Program:
    """Build from the cached binary when there is one (PoCL here: ~5 ms
    against ~65 ms from source in a new process), else from source, then
    keep its binary (reading it back costs ~0.3 s once per program and
    device on PoCL).  A cache that is missing, stale or not writable only
    means building from source."""
    path = _binary_path(context, source, options)
    if path is not None and path.is_file():
        try:
            program = cl.Program(context, list(context.devices), [path.read_bytes()])
            return program.build(options=options)
        except (cl.Error, OSError):
            pass  # a damaged or foreign file: rebuilt and replaced below
    program = cl.Program(context, source).build(options=options)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            partial = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.part")
            partial.write_bytes(program.binaries[0])
            os.replace(partial, path)  # atomic: a concurrent reader sees the old file or the new
        except (cl.Error, OSError):
            pass
    return program


def kernels(context: cl.Context, filename: str, prefix: str = "", **defines: int) -> dict[str, cl.Kernel]:
    """Every kernel of ``filename``, by name, built for ``context`` with
    ``defines`` (each a ``-DNAME=value``; pass only those the file uses) and
    ``prefix`` (generated source placed between the header and the file).

    Built on first request and cached; later calls return the same Kernel
    objects (shared: launch them through ``buffers.launch``).  A failed build
    raises KernelBuildError with the device names, the options and the
    compiler log.
    """
    key = (context, filename, prefix, tuple(sorted(defines.items())))
    with _lock:
        found = _programs.get(key)
        if found is None:
            options = _options(defines)
            try:
                program = _build(context, _source(filename, prefix), options)
            except cl.Error as error:
                devices = ", ".join(d.name for d in context.devices)
                raise KernelBuildError(
                    f"building {filename} with {' '.join(options)} failed on {devices}:\n{error}"
                ) from error
            found = {kernel.function_name: kernel for kernel in program.all_kernels()}
            _programs[key] = found
        return found


def program_count() -> int:
    """How many programs have been built in this process (for tests of the cache)."""
    with _lock:
        return len(_programs)
