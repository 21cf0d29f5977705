"""NormalsPipeline: every frame of a deforming mesh equals its own reference;
device arrays in and out; ownership; out-of-order results; refused frames,
exceptions and close never leave a wrong frame or a hung pipeline."""

from __future__ import annotations

import gc
import itertools
import time

import numpy as np
import pyopencl.array as cl_array
import pytest

import clnormals
from clnormals.backends import numpy as specification

from .helpers import assert_corners_match_reference, assert_matches_reference, load_real_mesh, procedural_mesh


def deforming_frames(base: np.ndarray, faces: np.ndarray, n_frames: int, seed: int = 0):
    """Distinct frames of a twist, a bend and noise; every 7th frame collapses
    some triangles (one corner moved onto another) to zero area."""
    rng = np.random.default_rng(seed)
    base = base.astype(np.float64)
    centre = base.mean(axis=0)
    extent = np.ptp(base, axis=0).max()
    height = (base[:, 1] - base[:, 1].min()) / np.ptp(base[:, 1])
    for t in range(n_frames):
        angle = 0.9 * np.sin(0.05 * t + 0.3) * height
        x, z = base[:, 0] - centre[0], base[:, 2] - centre[2]
        frame = base.copy()
        frame[:, 0] = centre[0] + np.cos(angle) * x - np.sin(angle) * z
        frame[:, 2] = centre[2] + np.sin(angle) * x + np.cos(angle) * z
        frame[:, 0] += 0.2 * extent * np.sin(0.07 * t) * height**2  # bend
        frame += 1e-3 * extent * rng.standard_normal(frame.shape)  # noise
        if t % 7 == 3:
            collapsed = faces[rng.choice(len(faces), size=max(1, len(faces) // 50), replace=False)]
            frame[collapsed[:, 1]] = frame[collapsed[:, 0]]
        yield frame.astype(np.float32)


def check_frames(pipe, frames, faces, delays=False):
    rng = np.random.default_rng(1)

    def source():
        for frame in frames:
            if delays:
                time.sleep(float(rng.uniform(0, 0.004)))  # host-side work of varying length
            yield frame

    kept = []
    for frame, normals in zip(frames, pipe.map(source()), strict=True):
        assert_matches_reference(normals, frame, faces, pipe.weighting)
        kept.append(normals)
    # every result is its own array, never reused by a later frame
    assert not any(np.shares_memory(a, b) for a, b in itertools.combinations(kept[:12], 2))
    return kept


@pytest.mark.slow
@pytest.mark.parametrize("weighting", ["area", "angle"])
def test_200_frames_of_a_real_mesh_each_match_their_reference(weighting, queue):
    mesh = load_real_mesh("rocker-arm.obj")
    faces = np.asarray(mesh.faces)
    frames = list(deforming_frames(np.asarray(mesh.vertices), faces, 200))
    assert len({f.tobytes() for f in frames}) == 200  # distinct
    topology = clnormals.Topology(faces, len(mesh.vertices))
    with clnormals.NormalsPipeline(topology, weighting=weighting, queue=queue) as pipe:
        check_frames(pipe, frames, faces, delays=True)


@pytest.mark.slow
@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_200_frames_of_a_procedural_mesh_each_match_their_reference(reorder, queue):
    base, faces = procedural_mesh(8000, seed=2)
    frames = list(deforming_frames(base, faces, 200, seed=3))
    topology = clnormals.Topology(faces, len(base), reorder=reorder)
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        check_frames(pipe, frames, faces, delays=True)


@pytest.mark.parametrize("rule", clnormals.RULES)
def test_corner_frames_match_their_reference(rule, queue):
    base, faces = procedural_mesh(3000, seed=4)
    frames = list(deforming_frames(base, faces, 12, seed=5))
    topology = clnormals.Topology(faces, len(base))
    with clnormals.NormalsPipeline(topology, crease_angle=20.0, rule=rule, queue=queue) as pipe:
        for frame, corners in zip(frames, pipe.map(frames), strict=True):
            assert corners.shape == (len(faces), 3, 3)
            assert_corners_match_reference(corners, frame, faces, 20.0, "area", rule)


def test_results_equal_the_one_call_api_bit_for_bit(queue):
    base, faces = procedural_mesh(5000, seed=6)
    topology = clnormals.Topology(faces, len(base))
    frames = list(deforming_frames(base, faces, 5))
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        for frame, normals in zip(frames, pipe.map(frames), strict=True):
            assert np.array_equal(normals, clnormals.vertex_normals(frame, topology, queue=queue))


def test_device_arrays_in_and_out(queue):
    base, faces = procedural_mesh(4000, seed=7)
    topology = clnormals.Topology(faces, len(base))
    frames = list(deforming_frames(base, faces, 4))
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        for frame in frames:
            expected = pipe.compute(frame)
            on_device = cl_array.to_device(queue, frame)
            assert np.array_equal(pipe.compute(on_device), expected)
            device_result = pipe.submit(on_device, out="device")
            array = device_result.result()
            assert isinstance(array, cl_array.Array) and array.shape == expected.shape
            assert np.array_equal(array.get(), expected)
            assert device_result.event is not None and device_result.done()


def test_out_of_order_results_and_ownership(queue):
    base, faces = procedural_mesh(4000, seed=8)
    topology = clnormals.Topology(faces, len(base))
    frames = list(deforming_frames(base, faces, 6))
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        expected = [pipe.compute(frame) for frame in frames]
        pending = [pipe.submit(frame) for frame in frames]
        for index in reversed(range(len(frames))):
            assert np.array_equal(pending[index].result(), expected[index])
        assert pending[0].result() is pending[0].result()
        # mutating a returned array affects no other frame
        first = pipe.compute(frames[0])
        first[...] = 0.0
        second = pipe.compute(frames[1])
        assert np.all(first == 0) and np.array_equal(second, expected[1])
        # the caller may change its input as soon as submit returns
        frame = frames[2].copy()
        submitted = pipe.submit(frame)
        frame[...] = 0.0
        assert np.array_equal(submitted.result(), expected[2])


def test_copy_false_reads_the_callers_frames(queue):
    base, faces = procedural_mesh(4000, seed=14)
    topology = clnormals.Topology(faces, len(base))
    frames = [np.ascontiguousarray(frame, np.float32) for frame in deforming_frames(base, faces, 8)]
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        expected = [pipe.compute(frame) for frame in frames]
        for got, want in zip(pipe.map(iter(frames), copy=False), expected, strict=True):
            assert np.array_equal(got, want)
        # frames submitted and then dropped with their results unread: the
        # pipeline keeps their memory alive until the device is done with it
        for frame in frames:
            pipe.submit(frame.copy(), copy=False)
        gc.collect()
        assert np.array_equal(pipe.compute(frames[3], copy=False), expected[3])
        with pytest.raises(ValueError, match="copy=False needs a float32 C-contiguous frame"):
            pipe.submit(frames[0].astype(np.float64), copy=False)
        with pytest.raises(ValueError, match="copy=False needs a float32 C-contiguous frame"):
            pipe.submit(np.asfortranarray(frames[0]), copy=False)
        bad = frames[0].copy()
        bad[5, 2] = np.inf
        with pytest.raises(ValueError, match="vertices must be finite"):
            pipe.submit(bad, copy=False)
        assert np.array_equal(pipe.compute(frames[1]), expected[1])


def test_a_dropped_pipeline_waits_for_its_frames(queue):
    base, faces = procedural_mesh(20000, seed=15)
    topology = clnormals.Topology(faces, len(base))
    frame = base.astype(np.float32)
    expected = clnormals.vertex_normals(frame, topology, queue=queue)
    pipe = clnormals.NormalsPipeline(topology, queue=queue)
    pending = pipe.submit(frame.copy(), copy=False)
    del pipe
    gc.collect()
    assert np.array_equal(pending.result(), expected)


def test_out_array_is_written(queue):
    base, faces = procedural_mesh(3000, seed=9)
    topology = clnormals.Topology(faces, len(base))
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        out = np.full((len(base), 3), np.nan, np.float32)
        assert pipe.submit(base, out=out).result() is out
        assert np.array_equal(out, pipe.compute(base))
        with pytest.raises(ValueError, match="out must have shape"):
            pipe.submit(base, out=np.zeros((3, 3), np.float32))
        with pytest.raises(ValueError, match="out must be one of"):
            pipe.submit(base, out="gpu")
        # a frame read in place (copy=False) is not its own out; a copied frame may be
        frame = base.copy()
        with pytest.raises(ValueError, match="out shares memory with another array"):
            pipe.submit(frame, out=frame, copy=False)
        assert np.array_equal(frame, base)
        assert pipe.submit(frame, out=frame).result() is frame
        assert np.array_equal(frame, pipe.compute(base))


@pytest.mark.parametrize(
    ("frame", "error", "message"),
    [
        (np.zeros((5, 3), np.float32), ValueError, "vertices must have shape"),
        ("positions", TypeError, "numpy.ndarray or pyopencl.array.Array"),
        (np.zeros((1, 3), np.int32), TypeError, "float32 or float64"),
        (None, ValueError, "vertices must be finite"),  # NaN, filled in below
    ],
)
def test_bad_frames_are_refused_and_the_pipeline_stays_usable(frame, error, message, queue):
    base, faces = procedural_mesh(2000, seed=10)
    topology = clnormals.Topology(faces, len(base))
    if frame is None:
        frame = base.copy()
        frame[17, 1] = np.nan
    elif isinstance(frame, np.ndarray) and frame.shape == (1, 3):
        frame = np.zeros((len(base), 3), np.int32)
    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        expected = pipe.compute(base)
        with pytest.raises(error, match=message):
            pipe.submit(frame)
        assert np.array_equal(pipe.compute(base), expected)
        # the same frame in the middle of map: earlier frames come out, then the error
        results = pipe.map([base, base, frame, base])
        assert np.array_equal(next(results), expected)
        with pytest.raises(error, match=message):
            list(results)
        assert np.array_equal(pipe.compute(base), expected)


def test_an_exception_in_the_frames_leaves_the_pipeline_usable(queue):
    base, faces = procedural_mesh(2000, seed=11)
    topology = clnormals.Topology(faces, len(base))

    def frames():
        yield base
        yield base * 1.5
        raise KeyError("the simulation failed")

    with clnormals.NormalsPipeline(topology, queue=queue) as pipe:
        seen = []
        with pytest.raises(KeyError, match="the simulation failed"):
            for normals in pipe.map(frames()):
                seen.append(normals)
        assert len(seen) == 1  # frame 0 came back; frame 1 was in flight when the error came
        for _ in pipe.map([base] * 5):  # stopping early leaves it usable too
            break
        assert np.array_equal(pipe.compute(base), seen[0])


def test_close_while_work_is_pending(queue):
    base, faces = procedural_mesh(3000, seed=12)
    topology = clnormals.Topology(faces, len(base))
    frames = list(deforming_frames(base, faces, 2))
    pipe = clnormals.NormalsPipeline(topology, queue=queue)
    pending = [pipe.submit(frame) for frame in frames]
    pipe.close()
    for frame, waiting in zip(frames, pending, strict=True):
        assert_matches_reference(waiting.result(), frame, faces, "area")
    with pytest.raises(RuntimeError, match="closed"):
        pipe.submit(frames[0])
    pipe.close()  # twice is fine
    assert "closed" in repr(pipe)


def test_batches_equal_frame_by_frame(queue):
    base, faces = procedural_mesh(3000, seed=13)
    topology = clnormals.Topology(faces, len(base))
    frames = np.stack(list(deforming_frames(base, faces, 7)))
    batch = clnormals.vertex_normals_batch(frames, topology, weighting="angle", queue=queue)
    corner_batch = clnormals.corner_normals_batch(frames, topology, crease_angle=25.0, rule="fan", queue=queue)
    assert batch.shape == frames.shape and corner_batch.shape == (len(frames), len(faces), 3, 3)
    for index, frame in enumerate(frames):
        assert np.array_equal(batch[index], clnormals.vertex_normals(frame, topology, weighting="angle", queue=queue))
        expected = clnormals.corner_normals(frame, topology, crease_angle=25.0, rule="fan", queue=queue)
        assert np.array_equal(corner_batch[index], expected)
    with pytest.raises(ValueError, match=r"frames must have shape \(T, V, 3\)"):
        clnormals.vertex_normals_batch(frames[0], topology)


def test_constructor_checks(queue):
    base, faces = procedural_mesh(100, seed=14)
    with pytest.raises(TypeError, match=r"topology must be a clnormals\.Topology"):
        clnormals.NormalsPipeline(faces)
    topology = clnormals.Topology(faces, len(base))
    with pytest.raises(ValueError, match="weighting must be one of"):
        clnormals.NormalsPipeline(topology, weighting="mean")
    with pytest.raises(ValueError, match="crease_angle must be in"):
        clnormals.NormalsPipeline(topology, crease_angle=-5)
    assert specification.vertex_normals(base, faces).shape == (len(base), 3)


@pytest.mark.parametrize("method", ["fused", "gather", "clusters", "ring"])
def test_each_method_gives_the_bits_of_the_one_call_api_with_that_method(method, queue):
    base, faces = procedural_mesh(4000, seed=15)
    topology = clnormals.Topology(faces, len(base))
    frames = list(deforming_frames(base, faces, 4, seed=3))
    with clnormals.NormalsPipeline(topology, weighting="angle", method=method, queue=queue) as pipe:
        assert pipe.method == method
        for frame, normals in zip(frames, pipe.map(frames), strict=True):
            assert_matches_reference(normals, frame, faces, "angle")
            expected = clnormals.vertex_normals(frame, topology, weighting="angle", method=method, queue=queue)
            assert np.array_equal(normals, expected)
    # only the cluster method builds a layout from the frames' positions
    from clnormals.backends.opencl.device_topology import constants_of

    built = constants_of(topology, queue.context).clusters() is not None
    assert built == (method == "clusters")


def test_method_checks(queue):
    base, faces = procedural_mesh(100, seed=16)
    topology = clnormals.Topology(faces, len(base))
    assert clnormals.NormalsPipeline(topology, queue=queue).method == "clusters"
    with pytest.raises(ValueError, match="method must be one of"):
        clnormals.NormalsPipeline(topology, method="slots")
    with pytest.raises(ValueError, match="method must be 'auto', 'clusters', 'ring', 'fused' or 'gather'"):
        clnormals.NormalsPipeline(topology, method="stream")
    with pytest.raises(ValueError, match="vertex normals of a Topology only"):
        clnormals.NormalsPipeline(topology, crease_angle=30.0, method="fused")
    with pytest.raises(ValueError, match="vertex normals of a Topology only"):
        clnormals.NormalsPipeline(clnormals.Grid((4, 5)), method="gather")
