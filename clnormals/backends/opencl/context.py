"""Choosing an OpenCL device, without ever prompting.

Order: an explicit ``queue=`` wins; else ``$PYOPENCL_CTX`` (pyopencl's own
convention, e.g. ``0:1``); else the best device found: a GPU if there is one,
else a PoCL (the one on TUNED_LLVM if any, else the newest), else the first
device.
"""

from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass

import pyopencl as cl


def pocl_affinity_default(environ, allowed_cpus: set[int] | None, cpu_count: int | None) -> str | None:
    """The value clnormals gives ``POCL_AFFINITY`` (PoCL pins its i-th worker
    thread to CPU i), or None to leave it alone.

    "1" only when the caller has not set it and this process may run on
    every CPU (``allowed_cpus``, from ``os.sched_getaffinity``, is all of
    ``range(cpu_count)``): PoCL pins to CPUs by number, so under a narrower
    set (``taskset``, a job scheduler) a worker could be moved outside it.

    Why: unpinned, PoCL's workers wake onto whichever core is free; after
    other work on the calling thread (the usual case: a simulation step
    between two normal calls) both often started on one core, and a small
    mesh's kernel took about twice its time (docs/performance.md: the bunny
    ~2.0 against ~1.3 ms, kernel only; large meshes unchanged).
    """
    if "POCL_AFFINITY" in environ or allowed_cpus is None or not cpu_count:
        return None
    return "1" if allowed_cpus == set(range(cpu_count)) else None


def _set_pocl_affinity_default() -> None:
    """Apply ``pocl_affinity_default`` to this process's environment.  PoCL
    reads it when it starts its devices (the first ``cl.get_platforms()``),
    so this runs when clnormals' OpenCL backend is imported; a PoCL already
    started in this process keeps its threads as they are."""
    try:
        allowed = os.sched_getaffinity(0)
    except (AttributeError, OSError):  # not Linux
        allowed = None
    global pocl_affinity_reason
    value = pocl_affinity_default(os.environ, allowed, os.cpu_count())
    if value is not None:
        os.environ["POCL_AFFINITY"] = value
        pocl_affinity_reason = "POCL_AFFINITY=1, set by clnormals (POCL_AFFINITY=0 before the import turns it off)"
    elif "POCL_AFFINITY" in os.environ:
        pocl_affinity_reason = f"POCL_AFFINITY={os.environ['POCL_AFFINITY']!r}, as set by the caller"
    else:
        pocl_affinity_reason = "POCL_AFFINITY unset: this process may not run on every CPU"


pocl_affinity_reason = ""
"""What ``_set_pocl_affinity_default`` did, for ``clnormals info``."""
_set_pocl_affinity_default()


class NoDeviceError(RuntimeError):
    """No OpenCL platform or device could be found."""


NO_DEVICE_HELP = (
    "clnormals found no OpenCL device. A CPU device comes from PoCL: "
    "`pip install pocl-binary-distribution` (Linux); or install your GPU vendor's OpenCL driver. "
    'Without OpenCL, pass backend="numpy" to use the float64 reference implementation.'
)


@dataclass(frozen=True)
class DeviceChoice:
    device: cl.Device
    reason: str


TUNED_LLVM = 14
"""The LLVM of the PoCL whose vectorizer the kernels are written for and
were measured fastest on (PyPI's PoCL 3.0).  With Debian 12's PoCL 3.1 (LLVM
15) installed beside it, both in one process, 2.22M vertices and grids of
2048 x 2048 on the Intel host (docs/performance.md, Vertex normals,
"Fifteenth session"): grid normals 13.73 ms on 3.0 against 42.58 on 3.1,
heightfields 6.82 against 31.80, the one-ring kernel after reorder_mesh
14.64 against 17.75, the one-shot stream kernel 67.81 against 75.90, the
cluster layout 21.71 against 20.91 (within noise) and fused 25.11 against
27.65.  So where several PoCLs are installed the default is the one on this
LLVM, not the newest."""


def pocl_llvm_major(platform) -> int | None:
    """The major version of the LLVM a PoCL platform was built on, from its
    version string ("... LLVM 14.0.6 ..."); None for another platform or a
    PoCL that names none."""
    if _pocl_version(platform) is None:
        return None
    match = re.search(r"\bLLVM (\d+)\.", platform.version)
    return int(match.group(1)) if match else None


def _pocl_version(platform: cl.Platform) -> tuple[int, ...] | None:
    if "Portable Computing Language" not in platform.name and "PoCL" not in platform.version:
        return None
    match = re.search(r"PoCL (\d+)\.(\d+)", platform.version)
    return (int(match.group(1)), int(match.group(2))) if match else (0, 0)


def all_devices() -> list[cl.Device]:
    """Every device of every platform, in platform order; raises NoDeviceError."""
    try:
        platforms = cl.get_platforms()
    except cl.Error as error:
        raise NoDeviceError(f"{NO_DEVICE_HELP} (pyopencl: {error})") from error
    devices = [d for p in platforms for d in p.get_devices()]
    if not devices:
        raise NoDeviceError(NO_DEVICE_HELP)
    return devices


def choose_device() -> DeviceChoice:
    """The default device and why it was chosen (ignores $PYOPENCL_CTX)."""
    devices = all_devices()
    gpus = [d for d in devices if d.type & cl.device_type.GPU]
    if gpus:
        return DeviceChoice(gpus[0], f"first GPU of {len(devices)} device(s)")
    pocl = [d for d in devices if _pocl_version(d.platform) is not None]
    if pocl:
        tuned = [d for d in pocl if pocl_llvm_major(d.platform) == TUNED_LLVM]
        candidates = tuned or pocl
        newest = max(candidates, key=lambda d: _pocl_version(d.platform))  # max keeps the first of equals
        version = ".".join(map(str, _pocl_version(newest.platform)))
        if tuned:
            which = f"PoCL {version} on LLVM {TUNED_LLVM}, the kernels' tuned compiler"
        else:
            which = f"newest PoCL ({version})"
        return DeviceChoice(newest, f"no GPU; {which}, of {len(devices)} device(s)")
    return DeviceChoice(devices[0], f"no GPU and no PoCL; first of {len(devices)} device(s)")


_default_lock = threading.Lock()
_default_queue: cl.CommandQueue | None = None
_default_reason = ""


def default_queue() -> cl.CommandQueue:
    """The process-wide default in-order queue, created on first use."""
    global _default_queue, _default_reason
    with _default_lock:
        if _default_queue is None:
            if os.environ.get("PYOPENCL_CTX"):
                try:
                    context = cl.create_some_context(interactive=False)
                except cl.Error as error:
                    raise NoDeviceError(
                        f"{NO_DEVICE_HELP} (PYOPENCL_CTX={os.environ['PYOPENCL_CTX']!r}: {error})"
                    ) from error
                _default_reason = f"PYOPENCL_CTX={os.environ['PYOPENCL_CTX']!r}"
            else:
                choice = choose_device()
                context = cl.Context([choice.device])
                _default_reason = choice.reason
            _default_queue = cl.CommandQueue(context)
        return _default_queue


def default_reason() -> str:
    """Why the default queue's device was chosen ('' before first use)."""
    return _default_reason
