"""The OpenCL plumbing: device choice, kernel lookup, program and topology
caches, build errors, poisoning, and the no-device error."""

from __future__ import annotations

import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pyopencl as cl
import pytest

import clnormals
from clnormals.backends.opencl import buffers, context, device_topology, programs

from .helpers import procedural_mesh


def fake_device(kind, platform_name, platform_version):
    return SimpleNamespace(type=kind, platform=SimpleNamespace(name=platform_name, version=platform_version))


POCL_30 = ("Portable Computing Language", "OpenCL 3.0 PoCL 3.0-rc2  Linux, Release, RELOC, LLVM 14.0.6, SLEEF")
POCL_31 = ("Portable Computing Language", "OpenCL 3.0 PoCL 3.1+debian  Linux, None+Asserts, RELOC, SPIR, LLVM 15.0.6")
POCL_60 = ("Portable Computing Language", "OpenCL 3.0 PoCL 6.0  Linux, Release, RELOC, LLVM 18.1.8")
NVIDIA = ("NVIDIA CUDA", "OpenCL 3.0 CUDA 12.4")


def test_device_choice_prefers_gpu_then_the_tuned_pocl_then_the_newest(monkeypatch):
    cpu30 = fake_device(cl.device_type.CPU, *POCL_30)
    cpu31 = fake_device(cl.device_type.CPU, *POCL_31)
    cpu60 = fake_device(cl.device_type.CPU, *POCL_60)
    gpu = fake_device(cl.device_type.GPU, *NVIDIA)
    monkeypatch.setattr(context, "all_devices", lambda: [cpu30, cpu31, gpu])
    choice = context.choose_device()
    assert choice.device is gpu and "GPU" in choice.reason
    monkeypatch.setattr(context, "all_devices", lambda: [cpu31, cpu30, cpu60])
    choice = context.choose_device()
    assert choice.device is cpu30 and "PoCL 3.0 on LLVM 14" in choice.reason
    monkeypatch.setattr(context, "all_devices", lambda: [cpu31, cpu60])
    choice = context.choose_device()
    assert choice.device is cpu60 and "newest PoCL (6.0)" in choice.reason


def test_pocl_llvm_major():
    assert context.pocl_llvm_major(SimpleNamespace(name=POCL_30[0], version=POCL_30[1])) == 14
    assert context.pocl_llvm_major(SimpleNamespace(name=POCL_31[0], version=POCL_31[1])) == 15
    assert context.pocl_llvm_major(SimpleNamespace(name=NVIDIA[0], version=NVIDIA[1] + ", LLVM 15.0.0")) is None


def test_default_queue_is_pocl_here(queue):
    assert isinstance(queue, cl.CommandQueue)
    assert context.default_reason()
    assert context.default_queue() is queue


def test_no_platform_error_explains_what_to_do(monkeypatch):
    def no_platforms():
        raise cl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")

    monkeypatch.setattr(cl, "get_platforms", no_platforms)
    with pytest.raises(context.NoDeviceError, match=r"pocl-binary-distribution.*backend=\"numpy\""):
        context.choose_device()


def test_kernel_dir_and_override(tmp_path, monkeypatch):
    assert (programs.kernel_dir() / "vertex_normals.cl").is_file()
    (tmp_path / programs.HEADER).write_text("")
    monkeypatch.setenv("CLNORMALS_KERNEL_DIR", str(tmp_path))
    assert programs.kernel_dir() == tmp_path


def test_build_error_carries_log(tmp_path, monkeypatch, queue):
    (tmp_path / programs.HEADER).write_text("")
    (tmp_path / "broken.cl").write_text("__kernel void broken(__global float *x) { x[0] = undefined_name; }\n")
    monkeypatch.setenv("CLNORMALS_KERNEL_DIR", str(tmp_path))
    with pytest.raises(
        programs.KernelBuildError, match=r"(?s)building broken.cl with -DX=1 failed on .*undefined_name"
    ):
        programs.kernels(queue.context, "broken.cl", X=1)


def test_programs_and_kernels_are_built_once(queue):
    first = programs.kernels(queue.context, "restore_order.cl")
    again = programs.kernels(queue.context, "restore_order.cl")
    assert first is again and first["restore_order"] is again["restore_order"]


def test_topology_uploaded_once_per_context(queue):
    vertices, faces = procedural_mesh(500)
    topology = clnormals.Topology(faces, len(vertices), reorder="rcm")
    clnormals.vertex_normals(vertices, topology, queue=queue)
    constants = device_topology.constants_of(topology, queue.context)
    slots = constants["slots"]
    clnormals.vertex_normals(vertices * 2, topology, queue=queue)
    assert device_topology.constants_of(topology, queue.context) is constants and constants["slots"] is slots


def test_poison_fills_nan(queue):
    buffer = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 64)
    buffers.poison(queue, buffer, 64)
    host = np.zeros(16, np.float32)
    cl.enqueue_copy(queue, host, buffer)
    assert np.isnan(host).all()


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_poisoned_output_catches_unwritten_rows(queue, monkeypatch, reorder):
    """If a kernel skipped rows, the poisoned output would show NaN: check
    that the harness itself detects it by launching over too few items."""
    vertices, faces = procedural_mesh(200)
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    assert topology.slots.size  # built before the launches are cut short (a device build would be cut too)
    # fewer work-items than vertices
    monkeypatch.setattr(buffers, "global_size", lambda n, local: (buffers.LOCAL_SIZE,))
    normals = clnormals.vertex_normals(vertices, topology, queue=queue)
    if reorder is None:  # only the first LOCAL_SIZE caller rows are written by the last pass
        assert np.isnan(normals[buffers.LOCAL_SIZE :]).all()
    else:  # LOCAL_SIZE internal rows computed; restore_order copies them (and NaN elsewhere) to caller rows
        computed = ~np.isnan(normals).any(axis=1)
        assert 0 < computed.sum() <= buffers.LOCAL_SIZE


def test_pyopencl_ctx_selects_the_device(monkeypatch):
    monkeypatch.setattr(context, "_default_queue", None)
    monkeypatch.setenv("PYOPENCL_CTX", "0:0")
    selected = context.default_queue()
    assert selected.device == cl.get_platforms()[0].get_devices()[0]
    assert context.default_reason() == "PYOPENCL_CTX='0:0'"


def test_explicit_queue_on_another_context(queue):
    vertices, faces = procedural_mesh(1000, seed=8)
    topology = clnormals.Topology(faces, len(vertices), reorder="rcm")
    other = cl.CommandQueue(cl.Context([queue.device]))
    first = clnormals.vertex_normals(vertices, topology, queue=queue)
    second = clnormals.vertex_normals(vertices, topology, queue=other)
    assert first.tobytes() == second.tobytes()
    assert device_topology.constants_of(topology, queue.context) is not device_topology.constants_of(
        topology, other.context
    )


def test_read_only_and_non_contiguous_inputs(queue):
    vertices, faces = procedural_mesh(500, seed=6)
    expected = clnormals.vertex_normals(vertices, faces, queue=queue)
    frozen = vertices.copy()
    frozen.flags.writeable = False
    assert np.array_equal(clnormals.vertex_normals(frozen, faces, queue=queue), expected)
    strided = np.asfortranarray(vertices.astype(np.float64))
    assert np.abs(clnormals.vertex_normals(strided, faces, queue=queue) - expected).max() == 0
    assert np.array_equal(vertices, frozen)  # inputs are never modified


def test_constants_wrap_frozen_topology_arrays_on_shared_memory(queue):
    """On a device that shares host memory a Topology's arrays are wrapped,
    not copied; that is safe only because they are frozen."""
    vertices, faces = procedural_mesh(300, seed=4)
    topology = clnormals.Topology(faces, len(vertices))
    clnormals.vertex_normals(vertices, topology, queue=queue)
    constants = device_topology.constants_of(topology, queue.context)
    for name in ("slots", "overflow_offsets"):
        array = getattr(topology, name)
        assert not array.flags.writeable
        host = np.empty_like(array)
        cl.enqueue_copy(queue, host, constants[name])
        assert np.array_equal(host, array)
        if buffers.shares_host_memory(queue.device):
            assert constants[name].hostbuf is array


def test_program_binaries_are_cached_across_processes(queue, tmp_path, monkeypatch):
    # a new process is simulated by emptying the in-process cache: the
    # second build must come from the binary the first one left, give the
    # same results, and a damaged file must only mean a rebuild
    from clnormals.backends.opencl import programs

    monkeypatch.setenv("CLNORMALS_CACHE_DIR", str(tmp_path))
    vertices, faces = procedural_mesh(3000, seed=3)
    built_from = []
    real_program = programs.cl.Program

    def spy(context, *args):
        built_from.append("binary" if len(args) == 2 else "source")
        return real_program(context, *args)

    monkeypatch.setattr(programs.cl, "Program", spy)
    monkeypatch.setattr(programs, "_programs", {})
    first = clnormals.vertex_normals(vertices, faces, weighting="angle", queue=queue)
    files = sorted((tmp_path / "programs").glob("*.bin"))
    assert built_from and set(built_from) == {"source"} and len(files) == len(built_from)

    built_from.clear()
    monkeypatch.setattr(programs, "_programs", {})
    again = clnormals.vertex_normals(vertices, faces, weighting="angle", queue=queue)
    assert set(built_from) == {"binary"} and again.tobytes() == first.tobytes()

    for file in files:
        file.write_bytes(b"not a program")
    built_from.clear()
    monkeypatch.setattr(programs, "_programs", {})
    damaged = clnormals.vertex_normals(vertices, faces, weighting="angle", queue=queue)
    assert built_from.count("source") == len(files) and damaged.tobytes() == first.tobytes()
    assert all(file.read_bytes() != b"not a program" for file in files)


def test_program_cache_can_be_turned_off(queue, tmp_path, monkeypatch):
    from clnormals.backends.opencl import programs

    monkeypatch.setenv("CLNORMALS_CACHE_DIR", "")
    monkeypatch.setattr(programs, "_programs", {})
    assert programs.cache_dir() is None
    vertices, faces = procedural_mesh(100)
    clnormals.vertex_normals(vertices, faces, queue=queue)
    monkeypatch.setenv("CLNORMALS_CACHE_DIR", str(tmp_path))
    assert programs.cache_dir() == tmp_path / "programs"


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_a_dropped_topology_is_freed_with_its_device_state(queue, reorder):
    """The device caches are keyed weakly on the Topology and must not hold
    it: before, every Topology a call ever used stayed alive with its
    buffers (one-shot calls' ones included, ~0.5 GB each at 2.22M vertices)."""
    import gc
    import weakref

    vertices, faces = procedural_mesh(2000)
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    alive = weakref.ref(topology)
    for _ in range(2):  # the second call builds the cluster layout
        clnormals.vertex_normals(vertices, topology, queue=queue)
    clnormals.corner_normals(vertices, topology, crease_angle=30, rule="fan", queue=queue)
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        pipe.compute(vertices)
    del topology, pipe
    gc.collect()
    assert alive() is None
    before = sum(isinstance(o, clnormals.Topology) for o in gc.get_objects())
    for _ in range(3):  # one-shot calls build a Topology each, inside
        clnormals.corner_normals(vertices, faces, crease_angle=30, queue=queue)
    gc.collect()
    assert sum(isinstance(o, clnormals.Topology) for o in gc.get_objects()) == before


def test_one_shot_scratch_is_reused_not_shared(queue):
    """One-shot corner calls take their scratch from buffers.spares and give
    it back when their Topology goes; a buffer is never handed to two
    workspaces at once."""
    vertices, faces = procedural_mesh(2000)
    clnormals.corner_normals(vertices, faces, crease_angle=30, queue=queue)
    kept = dict(buffers.spares._kept.get(queue.context, {}))
    assert "corner_vertex_normals" in kept
    first = device_topology.shared_workspace(clnormals.Topology(faces, len(vertices)), queue.context)
    second = device_topology.shared_workspace(clnormals.Topology(faces, len(vertices)), queue.context)
    nbytes = kept["corner_vertex_normals"].size
    a, b = first.scratch("corner_vertex_normals", nbytes), second.scratch("corner_vertex_normals", nbytes)
    assert a is kept["corner_vertex_normals"] and b is not a
    expected = clnormals.corner_normals(vertices, faces, crease_angle=30, backend="numpy")
    got = clnormals.corner_normals(vertices, faces, crease_angle=30, queue=queue)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_pocl_affinity_is_set_only_when_unset_and_every_cpu_is_allowed():
    every = set(range(4))
    assert context.pocl_affinity_default({}, every, 4) == "1"
    assert context.pocl_affinity_default({"POCL_AFFINITY": "0"}, every, 4) is None  # the caller's choice stays
    assert context.pocl_affinity_default({"POCL_AFFINITY": "1"}, every, 4) is None
    assert context.pocl_affinity_default({}, {2, 3}, 4) is None  # taskset: PoCL would pin outside the set
    assert context.pocl_affinity_default({}, {0, 1}, 4) is None
    assert context.pocl_affinity_default({}, None, 4) is None  # no sched_getaffinity (not Linux)
    assert context.pocl_affinity_default({}, every, None) is None


_THREAD_CPUS = """
import os, numpy as np, clnormals
vertices = np.random.default_rng(0).random((300, 3))
faces = np.random.default_rng(1).integers(0, 300, (500, 3))
clnormals.vertex_normals(vertices, faces)  # PoCL starts its worker threads
for task in sorted(os.listdir("/proc/self/task")):
    status = open(f"/proc/self/task/{task}/status").read().splitlines()
    print(next(line.split()[1] for line in status if line.startswith("Cpus_allowed_list")))
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads thread affinities from Linux's /proc")
@pytest.mark.parametrize("setting", [None, "0"])
def test_pocl_worker_threads_are_pinned_unless_the_caller_says_not(queue, setting):
    # a fresh process: PoCL reads POCL_AFFINITY when it starts its devices
    cpus = os.cpu_count() or 1
    if "Portable Computing Language" not in queue.device.platform.name or cpus < 2:
        pytest.skip("PoCL's pthread device on two or more CPUs")
    if os.sched_getaffinity(0) != set(range(cpus)):
        pytest.skip("this process may not run on every CPU (clnormals then leaves PoCL's threads alone)")
    environment = {key: value for key, value in os.environ.items() if key != "POCL_AFFINITY"}
    if setting is not None:
        environment["POCL_AFFINITY"] = setting
    result = subprocess.run(
        [sys.executable, "-c", _THREAD_CPUS], env=environment, capture_output=True, text=True, check=True
    )
    single = [cpus_of for cpus_of in result.stdout.split() if cpus_of.isdigit()]
    if setting is None:  # PoCL's workers, each on one CPU, spread over them
        # (each PoCL platform starts its own workers: with Debian's PoCL installed beside
        # PyPI's, two of them per CPU)
        assert len(single) >= 2 and len(set(single)) == min(cpus, len(single)), result.stdout
    else:
        assert single == [], result.stdout
