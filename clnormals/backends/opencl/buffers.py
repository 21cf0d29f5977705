"""Device buffers and launches: uploads, host results, scratch poisoning, and
the one way a kernel is launched.

On a device that shares host memory (PoCL, integrated GPUs) host arrays are
wrapped with USE_HOST_PTR instead of copied; measured on PoCL here, mapping
such a buffer costs ~0.1 ms at any size while copying 27 MB costs ~2-3 ms.
The one-shot calls and NormalsPipeline use the same two helpers for that:
``upload`` for positions in and ``HostOutput`` for results out.  A small
result is copied back even there: one read command costs less than a map
and its unmap (SMALL_RESULT_BYTES).
"""

from __future__ import annotations

import math
import os
import threading
import weakref

import numpy as np
import pyopencl as cl

POISON = os.environ.get("CLNORMALS_POISON", "") == "1"
"""When true, every output and scratch buffer is filled with NaN bits before
a kernel writes it, so that an element a kernel fails to write shows up as
NaN in the result.  Tests turn it on; it costs a fill per buffer."""

_NAN_BITS = np.array([0x7FC00000], dtype=np.uint32)  # a quiet float32 NaN; as int, -4194304 (-1 as a pair)

LOCAL_SIZE = 64
"""Work-items per group: a multiple of every GPU's SIMD width (32 or 64);
on PoCL it measured 1.5-2x faster than letting the driver choose (None).
The kernels work with any local size; this is only the host's choice."""

SMALL_RESULT_BYTES = 256 * 1024
"""Results up to this size go back through a device buffer and one read,
not a map of the host array: measured on PoCL here, a 1,024-vertex call took
0.11-0.14 ms that way against 0.17-0.18 with the map and unmap, still
0.38 against 0.43 ms at 16k vertices, and the two tied at 36k (432 KB)."""

WRAP_ALIGNMENT = 16
"""A host array is written in place only where its address is a multiple of
this: kernels store float4 rows into their outputs (corner_normals_scatter),
and every OpenCL buffer of their own is aligned at least as far.  Another
array (a view a few bytes into a larger one) gets a device buffer and a copy."""

launch_lock = threading.Lock()
"""Kernel objects are shared by every caller: setting a kernel's arguments
and enqueueing it must not interleave with another thread's (``launch``)."""


def local_size_limit(kernel: cl.Kernel, device: cl.Device) -> int:
    """The largest work-group size ``kernel`` may run with on ``device``."""
    return min(
        kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, device), device.max_work_group_size
    )


_fitting: dict[tuple[int, int, int], int] = {}


def fitting_local_size(kernel: cl.Kernel, device: cl.Device, preferred: int = LOCAL_SIZE) -> int:
    """The largest power of two <= ``preferred`` within the kernel's and the
    device's work-group limits (and the device's first-dimension limit).
    Remembered per kernel and device: the queries cost ~0.2 ms a launch."""
    key = (kernel.int_ptr, device.int_ptr, preferred)
    size = _fitting.get(key)
    if size is None:
        limit = min(local_size_limit(kernel, device), device.max_work_item_sizes[0])
        size = preferred
        while size > 1 and size > limit:
            size //= 2
        _fitting[key] = size
    return size


def global_size(n: int, local: int) -> tuple[int]:
    """n work-items rounded up to a whole number of groups of ``local`` (at
    least one group; kernels bounds-check their id)."""
    return (max(1, -(-n // local)) * local,)


def launch(
    kernel: cl.Kernel,
    queue: cl.CommandQueue,
    size,
    *args,
    local_size: tuple[int, ...] | None = None,
    wait_for=None,
) -> cl.Event:
    """Set ``kernel``'s arguments and enqueue it, under ``launch_lock``.

    size : int n, for n work-items in one dimension, padded to a whole number
        of groups of ``fitting_local_size`` (kernels bounds-check their id);
        or a tuple, the exact global size, with ``local_size`` given
    local_size : with a tuple ``size``: the group shape; checked against the
        kernel's and the device's limits (ValueError if it exceeds them)
    """
    device = queue.device
    if isinstance(size, (int, np.integer)):
        local = fitting_local_size(kernel, device)
        padded, local_size = global_size(int(size), local), (local,)
    else:
        padded = tuple(int(n) for n in size)
        if local_size is None or len(local_size) != len(padded):
            raise ValueError(f"a global size of {len(padded)} dimensions needs a local size as long")
        if math.prod(local_size) > local_size_limit(kernel, device) or any(
            group > limit for group, limit in zip(local_size, device.max_work_item_sizes, strict=False)
        ):
            raise ValueError(f"local size {local_size} exceeds the limits of {kernel.function_name} on {device.name}")
        if any(n % group for n, group in zip(padded, local_size, strict=True)):
            raise ValueError(f"global size {padded} is not a multiple of the local size {local_size}")
    with launch_lock:
        kernel.set_args(*args)
        return cl.enqueue_nd_range_kernel(queue, kernel, padded, local_size, wait_for=wait_for)


def completed(event: cl.Event) -> bool:
    """Whether ``event`` has completed (does not wait)."""
    return event.command_execution_status == cl.command_execution_status.COMPLETE


def shares_host_memory(device: cl.Device) -> bool:
    return bool(device.host_unified_memory)


def is_cpu(device: cl.Device) -> bool:
    """Whether ``device`` is a CPU (PoCL): its work-groups run their
    work-items one after another, on host threads."""
    return bool(device.type & cl.device_type.CPU)


def constant(context: cl.Context, array: np.ndarray) -> cl.Buffer:
    """A read-only device buffer of ``array``, which must never change
    afterwards (a Topology's frozen arrays, or a fresh array of the caller's).

    Where every device of the context shares host memory (PoCL) the buffer
    wraps the array itself (USE_HOST_PTR, kept alive by the buffer): copying
    108 MB measured 106 ms here, wrapping it ~0.  Elsewhere a device copy.
    Empty arrays give a 16-byte buffer, so that a kernel argument is valid."""
    flags = cl.mem_flags.READ_ONLY
    if array.nbytes == 0:
        return cl.Buffer(context, flags, 16)
    array = np.ascontiguousarray(array)
    if all(shares_host_memory(device) for device in context.devices):
        return cl.Buffer(context, flags | cl.mem_flags.USE_HOST_PTR, hostbuf=array)
    return cl.Buffer(context, flags | cl.mem_flags.COPY_HOST_PTR, hostbuf=array)


def new_buffer(context: cl.Context, nbytes: int) -> cl.Buffer:
    """A read-write buffer of at least ``nbytes``, for a kernel to fill.

    Where every device of the context shares host memory (PoCL) it wraps
    fresh numpy memory (USE_HOST_PTR, kept alive by the buffer, 64-byte
    aligned for vector loads): numpy asks Linux for huge pages for large
    arrays, so the first kernel that touches it faults in ~1/6 of the pages'
    cost of PoCL's own allocation (200 MB: +12 ms over a touched buffer
    against +80 ms, measured here).  Elsewhere a plain device buffer.
    Keep the buffer object until the kernels using it have completed: the
    host memory goes with it."""
    nbytes = max(int(nbytes), 16)
    if not all(shares_host_memory(device) for device in context.devices):
        return cl.Buffer(context, cl.mem_flags.READ_WRITE, nbytes)
    raw = np.empty(nbytes + 64, np.uint8)
    skip = -raw.ctypes.data % 64
    return cl.Buffer(context, cl.mem_flags.READ_WRITE | cl.mem_flags.USE_HOST_PTR, hostbuf=raw[skip : skip + nbytes])


def made_once(store: dict[str, cl.Buffer], lock: threading.Lock, name: str, make) -> cl.Buffer:
    """``store[name]``, made by ``make()`` (a buffer whose kernels it waited
    for: a caller on another queue may read it next) on the first request,
    under ``lock``; later requests take no lock."""
    buffer = store.get(name)
    if buffer is None:
        with lock:
            buffer = store.get(name)
            if buffer is None:
                buffer = store[name] = make()
    return buffer


class Spares:
    """Scratch buffers that finished calls hand back, one per (context,
    name), for the next call that needs one as large.

    A one-shot call builds a Topology, uses its scratch once and drops it:
    without this every such call would fault in fresh pages (a fresh 160 MB
    buffer's first kernel took 100-219 ms here, 14 ms once touched; corner
    normals at 2.22M vertices use that much).  The price is that the
    largest buffer of each name stays allocated between calls, as the one-
    shot stream's accumulators do.  Only buffers no kernel will still use
    may be given back."""

    def __init__(self):
        # re-entrant: ``give`` runs from finalizers, which the garbage
        # collector may start inside ``take`` on the same thread
        self._lock = threading.RLock()
        self._kept: weakref.WeakKeyDictionary[cl.Context, dict[str, cl.Buffer]] = weakref.WeakKeyDictionary()

    def take(self, context: cl.Context, name: str, nbytes: int) -> cl.Buffer:
        """A read-write buffer of at least ``nbytes`` (a kept one, or new)."""
        with self._lock:
            kept = self._kept.get(context, {})
            buffer = kept.get(name)
            if buffer is not None and buffer.size >= nbytes:
                del kept[name]
                return buffer
        return new_buffer(context, nbytes)  # its users complete before giving it back

    def give(self, context: cl.Context, buffers: dict[str, cl.Buffer]) -> None:
        """Keep ``buffers`` (by name) for later ``take`` calls: the larger
        of two of one name."""
        with self._lock:
            kept = self._kept.setdefault(context, {})
            for name, buffer in buffers.items():
                if name not in kept or kept[name].size < buffer.size:
                    kept[name] = buffer


spares = Spares()


def poison(queue: cl.CommandQueue, buffer: cl.Buffer, nbytes: int, pattern: np.ndarray = _NAN_BITS) -> None:
    """With POISON on, fill the first ``nbytes`` of ``buffer`` with NaN bits
    (or ``pattern``) before a kernel writes them."""
    if POISON and nbytes:
        if nbytes % pattern.nbytes:  # bytes of 0xFF: NaN as floats, -1 as ints, 255 as uint8
            pattern = np.array([0xFF], np.uint8)
        cl.enqueue_fill_buffer(queue, buffer, pattern, 0, nbytes)


def upload(queue: cl.CommandQueue, array: np.ndarray, device_buffer: cl.Buffer | None = None):
    """A read-only device buffer holding ``array`` (C-contiguous, non-empty),
    and the events a kernel reading it must wait for.

    Zero-copy where the device shares host memory: then ``array`` must stay
    alive and unchanged until the kernels reading it have finished.
    Elsewhere a non-blocking copy into ``device_buffer`` (or a new buffer).
    Returns ``(buffer, events)``."""
    context = queue.context
    if shares_host_memory(queue.device):
        return cl.Buffer(context, cl.mem_flags.READ_ONLY | cl.mem_flags.USE_HOST_PTR, hostbuf=array), None
    if device_buffer is None:
        device_buffer = cl.Buffer(context, cl.mem_flags.READ_ONLY, array.nbytes)
    return device_buffer, [cl.enqueue_copy(queue, device_buffer, array, is_blocking=False)]


class HostOutput:
    """A host array and the device buffer kernels write it through.

    On a device that shares host memory the kernels write the array itself,
    and a map after them makes it visible; elsewhere, for a result of at
    most SMALL_RESULT_BYTES, and for an array not WRAP_ALIGNMENT-aligned,
    the result is copied back.  ``finish`` does that without waiting (the
    pipeline), ``fetch`` waits (a one-shot call: a pipeline of depth one).
    Not poisoned here: the enqueue function that writes a buffer poisons it.
    """

    def __init__(self, queue: cl.CommandQueue, array: np.ndarray):
        """``array``: C-contiguous, every element written by the kernels."""
        self.queue = queue
        self.array = array
        self.zero_copy = (
            shares_host_memory(queue.device)
            and array.nbytes > SMALL_RESULT_BYTES
            and array.ctypes.data % WRAP_ALIGNMENT == 0
        )
        flags = cl.mem_flags.READ_WRITE  # some kernels finish rows in a second pass
        self.empty = array.nbytes == 0
        if self.empty:  # nothing to hand over; a valid kernel argument all the same
            self.buffer = cl.Buffer(queue.context, flags, 16)
        elif self.zero_copy:
            self.buffer = cl.Buffer(queue.context, flags | cl.mem_flags.USE_HOST_PTR, hostbuf=array)
        else:
            self.buffer = cl.Buffer(queue.context, flags, max(array.nbytes, 16))

    def finish(self, events) -> tuple[cl.Event, callable]:
        """Enqueue, after ``events``, what makes the result visible in the
        host array.  Returns ``(event, publish)``: once ``event`` is complete,
        ``publish()`` (once) completes the hand-over and the array is final."""
        queue, array = self.queue, self.array
        if self.empty:
            return cl.enqueue_marker(queue, wait_for=events), _nothing
        if not self.zero_copy:
            return cl.enqueue_copy(queue, array, self.buffer, wait_for=events, is_blocking=False), _nothing
        mapped, event = cl.enqueue_map_buffer(
            queue, self.buffer, cl.map_flags.READ, 0, array.shape, array.dtype, wait_for=events, is_blocking=False
        )

        def publish() -> None:
            if mapped.__array_interface__["data"][0] != array.__array_interface__["data"][0]:
                array[...] = mapped  # a driver that maps through a copy
            mapped.base.release(queue)

        return event, publish

    def fetch(self, events) -> np.ndarray:
        """Wait for ``events`` and the hand-over; return the host array."""
        event, publish = self.finish(events)
        event.wait()
        publish()
        if self.zero_copy and not self.empty:
            self.queue.finish()  # the unmap too, before the caller may drop the buffer's memory
        return self.array


def _nothing() -> None:
    pass
