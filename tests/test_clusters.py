"""The cluster layout (backends/opencl/clusters.py): its invariants, read
back from the device; results independent of how the mesh was cut; the
vertices no cluster takes; and "auto", whose first call (no layout) and
later calls (the layout) give the same bits."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest
import trimesh

import clnormals
from clnormals import validate
from clnormals.backends.opencl import OpenCL, clusters, range_check
from clnormals.backends.opencl.device_topology import constants_of

from .helpers import (
    REAL_MESHES,
    angles_deg,
    assert_corners_match_reference,
    assert_matches_reference,
    load_real_mesh,
    procedural_mesh,
)

WEIGHTINGS = clnormals.WEIGHTINGS


def _read(queue, buffer: cl.Buffer, dtype, count: int) -> np.ndarray:
    array = np.empty(count, dtype)
    if count:
        cl.enqueue_copy(queue, array, buffer)
    return array


def _layout_arrays(queue, layout: clusters.ClusterLayout, n_vertices: int) -> dict[str, np.ndarray]:
    b, n = layout.buffers, layout.n_clusters
    arrays = {
        "ranges": _read(queue, b["ranges"], np.int32, 2 * n).reshape(-1, 2),
        "table_offsets": _read(queue, b["table_offsets"], np.int32, n + 1),
        "triangle_offsets": _read(queue, b["triangle_offsets"], np.int32, n + 1),
        "entry_offsets": _read(queue, b["entry_offsets"], np.int32, n_vertices + 1),
        "listed": _read(queue, b["listed"], np.int32, layout.n_listed),
    }
    arrays["table"] = _read(queue, b["table"], np.int32, int(arrays["table_offsets"][-1]))
    arrays["triangles"] = _read(queue, b["triangles"], np.uint32, int(arrays["triangle_offsets"][-1]))
    arrays["entries"] = _read(queue, b["entries"], np.uint16, int(arrays["entry_offsets"][-1]))
    return arrays


def _check_layout(queue, vertices, faces, reorder=None, group=None):
    """Build a layout and check every invariant the kernels rely on."""
    faces = np.asarray(faces, np.int32)
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    group = group or clusters.group_size(queue.context, "area")
    layout = clusters.build(queue, topology, vertices, group)
    a = _layout_arrays(queue, layout, len(vertices))
    bounds = clusters.limits(queue.device)
    faces_at = [[] for _ in range(len(vertices))]  # (face, corner) of each vertex, caller ids, face order
    for f, face in enumerate(faces):
        for k, v in enumerate(face):
            faces_at[v].append((f, k))
    seen = np.zeros(len(vertices), np.int64)
    seen[a["listed"]] += 1
    for c, (start, end) in enumerate(a["ranges"]):
        owned = end - start
        assert 1 <= owned <= group
        table = a["table"][a["table_offsets"][c] : a["table_offsets"][c + 1]]
        assert owned <= table.size <= bounds.table and np.unique(table).size == table.size
        triangles = a["triangles"][a["triangle_offsets"][c] : a["triangle_offsets"][c + 1]]
        assert triangles.size <= bounds.triangles and np.all(triangles >> 30 == 0)
        corners = np.stack([(triangles >> (10 * j)) & 1023 for j in range(3)], axis=1).astype(np.int64)
        assert np.all(corners < table.size)
        cluster_faces = table[corners]
        # the triangles are exactly the distinct faces touching an owned vertex, corners in order
        owned_vertices = table[:owned]
        touching = sorted({f for v in owned_vertices for f, _ in faces_at[v]})
        assert sorted(map(tuple, cluster_faces)) == sorted(map(tuple, faces[touching]))
        seen[owned_vertices] += 1
        for local, v in enumerate(owned_vertices):
            i = start + local
            entries = a["entries"][a["entry_offsets"][i] : a["entry_offsets"][i + 1]]
            assert entries.size == len(faces_at[v])
            t, k = entries >> 2, entries & 3
            assert np.all(t < triangles.size) and np.all(cluster_faces[t, k] == v)
            # in the vertex's CSR order: increasing internal face
            if not topology.is_reordered:
                matched = [np.flatnonzero((faces == cluster_faces[ti]).all(axis=1))[0] for ti in t]
                assert matched == sorted(matched)
    assert np.all(seen == 1), "every vertex owned by exactly one cluster or listed"
    return layout


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_layout_invariants_on_procedural_meshes(reorder, queue):
    vertices, faces = procedural_mesh(700, seed=3)
    _check_layout(queue, vertices, faces, reorder)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    _check_layout(queue, sphere.vertices.astype(np.float32), sphere.faces, reorder, group=16)


def test_layout_invariants_on_a_real_mesh(queue):
    mesh = load_real_mesh("fandisk.obj")
    _check_layout(queue, np.asarray(mesh.vertices, np.float32), mesh.faces)


def _sphere_in_random_order(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere whose vertex ids are shuffled: its index order is no locality order."""
    sphere = trimesh.creation.icosphere(subdivisions=4)
    permutation = np.random.default_rng(seed).permutation(len(sphere.vertices))
    vertices = np.empty_like(sphere.vertices, np.float32)
    vertices[permutation] = sphere.vertices
    return vertices, permutation[sphere.faces].astype(np.int32)


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_each_cluster_owns_its_vertices_in_increasing_caller_id(reorder, queue):
    """The Morton order is cut into blocks of a group, each in caller order
    (clusters.caller_order_within_blocks), so that a cluster reads and writes
    its owned vertices in address order: its table's owned part increases,
    for whole clusters and for the halves of cut ones alike."""
    vertices, faces = _sphere_in_random_order(seed=5)  # caller ids unrelated to the Morton order
    for group in (None, 16):
        layout = _check_layout(queue, vertices, faces, reorder, group=group)
        a = _layout_arrays(queue, layout, len(vertices))
        for c, (start, end) in enumerate(a["ranges"]):
            owned = a["table"][a["table_offsets"][c] : a["table_offsets"][c] + end - start]
            assert np.all(np.diff(owned) > 0), c


@pytest.mark.parametrize("repeats", [0, 300])
def test_layout_from_stream_ranks_equals_the_layout_from_the_csr(repeats, queue):
    """Built without a CSR (each corner's rank in its face stream plus the
    stream's base), the layout is the one a CSR gives, element for element,
    also where rows pass 255 corners (a face repeated); and the CSR is only
    built for the listed vertices' rows."""
    mesh = load_real_mesh("fandisk.obj") if "fandisk.obj" in REAL_MESHES else trimesh.creation.icosphere(4)
    vertices = np.asarray(mesh.vertices, np.float32)
    faces = np.vstack([mesh.faces, np.repeat(mesh.faces[:1], repeats, axis=0)]).astype(np.int32)
    group = clusters.group_size(queue.context, "area")
    from_ranks = clnormals.Topology(faces, len(vertices))
    layout = clusters.build(queue, from_ranks, vertices, group)
    assert from_ranks.has_vertex_layout == (layout.n_listed > 0) == (repeats > 0)
    from_csr = clnormals.Topology(faces, len(vertices))
    assert from_csr.csr_offsets.size == len(vertices) + 1  # the host's CSR: the build takes its slots, as one stream
    expected = clusters.build(queue, from_csr, vertices, group)
    got, want = _layout_arrays(queue, layout, len(vertices)), _layout_arrays(queue, expected, len(vertices))
    assert (layout.n_clusters, layout.n_listed) == (expected.n_clusters, expected.n_listed)
    for name, array in want.items():
        assert np.array_equal(got[name], array), name


def test_build_scratch_is_kept_for_the_next_build_within_its_budget(queue, monkeypatch):
    """The walk goes back to buffers.spares after a build, unless it passes
    KEPT_SCRATCH_BYTES; either way the next build gives the same layout."""
    from clnormals.backends.opencl import buffers

    mesh = trimesh.creation.icosphere(subdivisions=3)
    vertices, faces = mesh.vertices.astype(np.float32), np.asarray(mesh.faces, np.int32)
    group = clusters.group_size(queue.context, "area")
    layouts = []
    for limit in (clusters.KEPT_SCRATCH_BYTES, 0):
        monkeypatch.setattr(clusters, "KEPT_SCRATCH_BYTES", limit)
        buffers.spares.take(queue.context, "cluster_walk", 0)  # whatever an earlier build left
        layouts.append(clusters.build(queue, clnormals.Topology(faces, len(vertices)), vertices, group))
        kept = buffers.spares._kept.get(queue.context, {})
        assert ("cluster_walk" in kept) == (limit > 0)
    first, second = (_layout_arrays(queue, layout, len(vertices)) for layout in layouts)
    assert all(np.array_equal(first[name], second[name]) for name in first)


def _fan(n_rim: int) -> tuple[np.ndarray, np.ndarray]:
    """A cone: a centre vertex with n_rim faces (its 1-ring passes any cluster's table)."""
    angles = np.linspace(0, 2 * np.pi, n_rim, endpoint=False)
    rim = np.stack([np.cos(angles), np.sin(angles), 0.3 * np.sin(5 * angles)], axis=1)
    vertices = np.vstack([[0, 0, 1], rim]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n_rim] for i in range(n_rim)], np.int32)
    return vertices, faces


@pytest.mark.parametrize("reorder", [None, "rcm"])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_a_vertex_past_the_limits_is_listed(weighting, reorder, queue):
    vertices, faces = _fan(600)
    layout = _check_layout(queue, vertices, faces, reorder)
    assert layout.n_listed >= 1
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    first = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)  # rows kernel
    normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, method="clusters", queue=queue)
    assert np.array_equal(first, normals)
    assert_matches_reference(normals, vertices, faces, weighting)


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_a_vertex_of_many_corners_in_a_small_ring_is_listed(weighting, queue):
    """A vertex with 255 corners or more is listed even when its 1-ring would
    fit a cluster (here one face repeated 300 times): the build places rows
    by each corner's slot, which is clipped at 255."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    vertices = sphere.vertices.astype(np.float32)
    faces = np.vstack([sphere.faces, np.repeat(sphere.faces[:1], 300, axis=0)]).astype(np.int32)
    layout = _check_layout(queue, vertices, faces)
    listed = _read(queue, layout.buffers["listed"], np.int32, layout.n_listed)
    assert set(faces[0]) <= set(listed.tolist())
    topology = clnormals.Topology(faces, len(vertices))
    first = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)  # rows kernel
    normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, method="clusters", queue=queue)
    assert np.array_equal(first, normals)
    assert_matches_reference(normals, vertices, faces, weighting)


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_results_do_not_depend_on_the_cut(weighting, queue):
    """Each vertex sums its faces' terms in its own CSR order, so the cut
    (group size, and the positions the locality order came from) leaves
    every bit the same."""
    mesh = load_real_mesh("spot.obj") if "spot.obj" in REAL_MESHES else trimesh.creation.icosphere(subdivisions=4)
    vertices, faces = np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces)
    results = []
    rng = np.random.default_rng(7)
    for group, locality in [(None, vertices), (16, vertices), (None, rng.standard_normal(vertices.shape))]:
        topology = clnormals.Topology(faces, len(vertices))
        constants = constants_of(topology, queue.context)
        group = group or clusters.group_size(queue.context, weighting)
        constants._clusters = clusters.build(queue, topology, locality.astype(np.float32), group)
        results.append(
            clnormals.vertex_normals(vertices, topology, weighting=weighting, method="clusters", queue=queue)
        )
    assert all(np.array_equal(results[0], r) for r in results[1:])
    assert_matches_reference(results[0], vertices, faces, weighting)


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_both_limits_give_the_same_bits(weighting, queue, monkeypatch):
    """A device with less local memory gets SMALL clusters (limits): a
    valid layout of smaller clusters, and every bit of the LARGE one's
    vertex and corner normals."""
    mesh = load_real_mesh("spot.obj") if "spot.obj" in REAL_MESHES else trimesh.creation.icosphere(subdivisions=4)
    vertices, faces = np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32)
    results, n_clusters = [], []
    for bounds in (clusters.LARGE, clusters.SMALL):
        monkeypatch.setattr(clusters, "limits", lambda device, bounds=bounds: bounds)
        layout = _check_layout(queue, vertices, faces)
        assert layout.group <= bounds.group  # a device may allow fewer
        n_clusters.append(layout.n_clusters)
        topology = clnormals.Topology(faces, len(vertices))
        normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, method="clusters", queue=queue)
        corners = [
            clnormals.corner_normals(vertices, topology, crease_angle=30.0, weighting=weighting, rule=rule, queue=queue)
            for rule in clnormals.RULES
        ]
        results.append((normals, *corners))
    assert n_clusters[1] > n_clusters[0]  # SMALL's clusters are smaller
    assert all(np.array_equal(a, b) for a, b in zip(*results, strict=True))
    assert_matches_reference(results[0][0], vertices, faces, weighting)


def test_limits_follow_the_devices_local_memory():
    class Device:
        def __init__(self, local_mem_size):
            self.local_mem_size = local_mem_size

    assert clusters.limits(Device(48 * 1024)) == clusters.LARGE
    assert clusters.limits(Device(32 * 1024)) == clusters.SMALL
    assert clusters.LARGE.local_bytes <= 40 * 1024 and clusters.SMALL.local_bytes <= 24 * 1024
    assert clusters.LARGE.hash >= 2 * clusters.LARGE.table and clusters.LARGE.table <= 1024


@pytest.mark.parametrize("lanes", [8, 1])
def test_limits_count_the_kernels_local_memory(queue, lanes, monkeypatch):
    """Limits.local_bytes is what the compiled weighted kernel takes (the
    GPU form's one local int beside it), so limits() leaves what it says."""
    monkeypatch.setattr(clusters, "lanes", lambda device: lanes)  # the form built here, as the forms' test does
    kernel = clusters._program(queue.context, "angle")["vertex_normals_clusters"]
    taken = kernel.get_work_group_info(cl.kernel_work_group_info.LOCAL_MEM_SIZE, queue.device)
    bounds = clusters.limits(queue.device)
    assert bounds.local_bytes <= taken <= bounds.local_bytes + 16


@pytest.mark.parametrize("reorder", [None, "rcm"])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_auto_builds_the_layout_on_the_second_call_with_the_same_bits(weighting, reorder, queue):
    vertices, faces = procedural_mesh(2000, seed=5)
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    constants = constants_of(topology, queue.context)
    first = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)
    assert constants.clusters() is None  # the first call builds no layout
    second = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)
    assert constants.clusters() is not None
    assert np.array_equal(first, second)
    assert_matches_reference(second, vertices, faces, weighting)


def test_pipeline_runs_on_the_layout_with_the_same_bits(queue):
    vertices, faces = procedural_mesh(3000, seed=11)
    topology = clnormals.Topology(faces, len(vertices))
    frames = [vertices * np.float32(1 + 0.1 * i) + np.float32(i) for i in range(4)]
    with clnormals.NormalsPipeline(topology, queue=queue) as pipeline:
        results = list(pipeline.map(frames))
    assert constants_of(topology, queue.context).clusters() is not None
    for frame, result in zip(frames, results, strict=True):
        expected = clnormals.vertex_normals(frame, topology, method="clusters", queue=queue)
        assert np.array_equal(result, expected)


@pytest.mark.parametrize("crease_angle", [None, 30.0])
def test_a_pipelines_layout_comes_from_its_first_frame_not_its_warm_up(crease_angle, queue):
    """NormalsPipeline warms up on a frame of zeros, which gives no Morton
    order: the layout is built from the first frame submitted (the same
    arrays as a build from those positions), and frames of equal points
    before it run without a layout, with the same bits."""
    vertices, faces = _sphere_in_random_order(seed=2)
    topology = clnormals.Topology(faces, len(vertices))
    options = {} if crease_angle is None else {"crease_angle": crease_angle}
    with clnormals.NormalsPipeline(topology, queue=queue, **options) as pipeline:
        assert constants_of(topology, queue.context).clusters() is None
        collapsed = np.full_like(vertices, 0.5)
        assert not np.any(pipeline.compute(collapsed))  # every face of zero area
        assert constants_of(topology, queue.context).clusters() is None
        results = list(pipeline.map([vertices, vertices * np.float32(2)]))
    layout = constants_of(topology, queue.context).clusters()
    assert layout is not None
    group = clusters.group_size(queue.context, "area")
    direct = clusters.build(queue, clnormals.Topology(faces, len(vertices)), vertices, group)
    built, expected = _layout_arrays(queue, layout, len(vertices)), _layout_arrays(queue, direct, len(vertices))
    for name, array in expected.items():
        assert np.array_equal(built[name], array), name
    compute = clnormals.vertex_normals if crease_angle is None else clnormals.corner_normals
    assert np.array_equal(results[0], compute(vertices, clnormals.Topology(faces, len(vertices)), **options))


def test_positions_of_no_extent_build_no_layout(queue):
    """method="clusters" on points that are all equal runs the rows kernel
    (the same bits) and leaves the layout to the next call."""
    vertices, faces = procedural_mesh(3000, seed=12)
    topology = clnormals.Topology(faces, len(vertices))
    collapsed = np.full_like(vertices, -2.0)

    def rows(points):  # a Topology's first call runs the rows kernel
        return clnormals.vertex_normals(points, clnormals.Topology(faces, len(points)), queue=queue)

    first = clnormals.vertex_normals(collapsed, topology, method="clusters", queue=queue)
    assert constants_of(topology, queue.context).clusters() is None
    assert np.array_equal(first, rows(collapsed)) and not np.any(first)
    normals = clnormals.vertex_normals(vertices, topology, method="clusters", queue=queue)
    assert constants_of(topology, queue.context).clusters() is not None
    assert np.array_equal(normals, rows(vertices))
    assert_matches_reference(normals, vertices, faces, "area")


def test_empty_and_isolated(queue):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], np.float32)
    normals = clnormals.vertex_normals(vertices, clnormals.Topology([[0, 1, 2]], 4), method="clusters")
    assert np.array_equal(normals[3], [0, 0, 0]) and np.allclose(normals[:3], [0, 0, 1])
    empty = clnormals.vertex_normals(np.zeros((0, 3), np.float32), clnormals.Topology(np.zeros((0, 3), int), 0))
    assert empty.shape == (0, 3)


@pytest.mark.parametrize("rule", clnormals.RULES)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_corner_normals_on_the_layout_keep_their_bits(weighting, rule, queue):
    """Corner normals' first stage runs on the same terms: the first call
    (CSR) and later ones (the layout) agree bit for bit, and match the
    reference of the rule."""
    mesh = load_real_mesh("fandisk.obj") if "fandisk.obj" in REAL_MESHES else trimesh.creation.box()
    vertices, faces = np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces)
    topology = clnormals.Topology(faces, len(vertices))
    constants = constants_of(topology, queue.context)
    options = {"crease_angle": 30.0, "weighting": weighting, "rule": rule, "queue": queue}
    first = clnormals.corner_normals(vertices, topology, **options)
    assert constants.clusters() is None
    second = clnormals.corner_normals(vertices, topology, **options)
    assert constants.clusters() is not None
    assert np.array_equal(first, second)
    assert_corners_match_reference(second, vertices, faces, 30.0, weighting, rule)
    with clnormals.NormalsPipeline(topology, crease_angle=30.0, weighting=weighting, rule=rule, queue=queue) as pipe:
        assert np.array_equal(pipe.compute(vertices), second)


@pytest.mark.parametrize("rule", clnormals.RULES)
def test_smooth_corners_carry_the_vertex_normals_bits(rule, queue):
    sphere = trimesh.creation.icosphere(subdivisions=3)
    vertices, faces = sphere.vertices.astype(np.float32), sphere.faces
    topology = clnormals.Topology(faces, len(vertices))
    smooth = clnormals.vertex_normals(vertices, topology, queue=queue)
    for _ in range(2):  # the second call on this Topology builds the layout
        corners = clnormals.corner_normals(vertices, topology, crease_angle=30.0, rule=rule, queue=queue)
        assert np.array_equal(corners, smooth[faces])


def test_concurrent_first_calls_share_one_layout(queue, monkeypatch):
    """Threads racing on a fresh Topology: the layout is built once, and
    every result has the bits of a serial call."""
    from concurrent.futures import ThreadPoolExecutor

    vertices, faces = procedural_mesh(4000, seed=2)
    expected = clnormals.vertex_normals(vertices, clnormals.Topology(faces, len(vertices)), queue=queue)
    topology = clnormals.Topology(faces, len(vertices))
    built = []
    real_build = clusters.build
    monkeypatch.setattr(clusters, "build", lambda *args, **kwargs: built.append(1) or real_build(*args, **kwargs))
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda _: clnormals.vertex_normals(vertices, topology, queue=queue), range(24)))
    assert len(built) == 1
    assert all(np.array_equal(result, expected) for result in results)


@pytest.mark.parametrize("reorder", [None, "rcm"])
def test_layout_built_through_copies_as_on_a_discrete_gpu(reorder, queue, monkeypatch):
    """With every buffer copied to and from the device (as on a GPU with its
    own memory; here PoCL told it shares none), the layout and the results
    are the same: nothing reads a device result the host was not handed."""
    from clnormals.backends.opencl import buffers

    vertices, faces = procedural_mesh(1500, seed=9)
    shared = clnormals.vertex_normals(
        vertices, clnormals.Topology(faces, len(vertices), reorder=reorder), method="clusters", queue=queue
    )
    monkeypatch.setattr(buffers, "shares_host_memory", lambda device: False)
    _check_layout(queue, vertices, faces, reorder)
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    copied = clnormals.vertex_normals(vertices, topology, method="clusters", queue=queue)
    assert np.array_equal(shared, copied)
    assert_matches_reference(copied, vertices, faces, "area")


def _shuffled_mesh_with_a_listed_vertex(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A procedural mesh and _fan(600) beside it (its centre is listed), the
    vertices in a random order."""
    sphere, sphere_faces = procedural_mesh(3000, seed=seed)
    fan, fan_faces = _fan(600)
    vertices = np.vstack([sphere, fan + np.float32(3)]).astype(np.float32)
    faces = np.vstack([sphere_faces, fan_faces + len(sphere)])
    shuffle = np.random.default_rng(seed).permutation(len(vertices))
    return np.ascontiguousarray(vertices[shuffle]), np.argsort(shuffle).astype(np.int32)[faces]


@pytest.mark.parametrize("lanes", [8, 1])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_normals_written_by_sequence_index_then_restored_keep_their_bits(weighting, lanes, queue, monkeypatch):
    """A layout that works_in_sequence (the cluster kernel's rows by
    sequence index into poisoned scratch, restore_order to caller order,
    then the listed vertices' rows) gives the bits of the straight writes and
    of the CSR rows kernel, in both forms and in a pipeline, with the rows
    written as streaming stores (streams_rows) or as plain ones."""
    monkeypatch.setattr(clusters, "lanes", lambda device: lanes)
    vertices, faces = _shuffled_mesh_with_a_listed_vertex(seed=4)
    topology = clnormals.Topology(faces, len(vertices))
    rows = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)  # the first call
    layout = constants_of(topology, queue.context).build_clusters(queue, vertices, weighting)
    assert layout.n_listed >= 1
    results = {}
    for in_sequence in (False, True):
        for streaming in (False, True):
            layout.works_in_sequence, layout.streams_rows = in_sequence, streaming
            options = {"weighting": weighting, "method": "clusters", "queue": queue}
            results[in_sequence, streaming] = clnormals.vertex_normals(vertices, topology, **options)
    for result in results.values():
        assert np.array_equal(result, rows)
    assert_matches_reference(results[True, True], vertices, faces, weighting)
    frames = [vertices * np.float32(1 + 0.1 * i) for i in range(3)]
    with clnormals.NormalsPipeline(topology, weighting=weighting, queue=queue) as pipeline:
        piped = list(pipeline.map(frames))
    for frame, normals in zip(frames, piped, strict=True):
        assert np.array_equal(normals, clnormals.vertex_normals(frame, topology, weighting=weighting, queue=queue))


@pytest.mark.parametrize("lanes", [8, 1])
@pytest.mark.parametrize("rule", clnormals.RULES)
def test_corner_normals_from_positions_in_sequence_keep_their_bits(rule, lanes, queue, monkeypatch):
    """Where the layout works_in_sequence, the corner normals' stage 1 too
    reads the positions brought to sequence order (into poisoned scratch)
    through the table's sequence indices: the bits of the caller-order read
    and of a Topology's first call (from its CSR), in both forms."""
    monkeypatch.setattr(clusters, "lanes", lambda device: lanes)
    vertices, faces = _shuffled_mesh_with_a_listed_vertex(seed=5)
    topology = clnormals.Topology(faces, len(vertices))
    options = {"crease_angle": 30.0, "weighting": "angle", "rule": rule, "queue": queue}
    first = clnormals.corner_normals(vertices, topology, **options)  # from the CSR
    layout = constants_of(topology, queue.context).build_clusters(queue, vertices, "angle")
    assert layout.n_listed >= 1
    results = {}
    for in_sequence in (False, True):
        layout.works_in_sequence = in_sequence
        results[in_sequence] = clnormals.corner_normals(vertices, topology, **options)
    assert np.array_equal(results[False], first)
    assert np.array_equal(results[True], first)
    assert_corners_match_reference(results[True], vertices, faces, 30.0, "angle", rule)


def test_rows_lines_per_vertex_counts_each_blocks_lines():
    # 12-byte rows: ids 0-5 on line 0, 6-10 on line 1, 11-15 on line 2
    assert clusters.rows_lines_per_vertex(np.arange(16), 16) == 3 / 16
    # blocks of 8: ids 0-7 on lines 0 and 1, ids 8-15 on lines 1 and 2 (each block counts its own)
    assert clusters.rows_lines_per_vertex(np.arange(16), 8) == 4 / 16
    assert clusters.rows_lines_per_vertex(np.arange(0, 96, 6), 16) == 1.0  # 72 bytes apart: a line each
    assert clusters.rows_lines_per_vertex(np.zeros(0, np.int32), 16) == 0.0


def test_only_large_scattered_orders_write_in_sequence_and_only_in_the_cpu_form(monkeypatch):
    group = 384
    n = group * -(-clusters.IN_SEQUENCE_MIN_VERTICES // group)  # whole blocks, at least the fewest
    in_file_order = np.arange(n)
    scattered = np.sort(np.random.default_rng(0).permutation(n).reshape(-1, group), axis=1).ravel()
    monkeypatch.setattr(clusters, "lanes", lambda device: 8)
    assert clusters.rows_lines_per_vertex(in_file_order, group) < clusters.IN_SEQUENCE_LINES
    assert not clusters.in_sequence_pays(None, in_file_order, group)
    assert clusters.in_sequence_pays(None, scattered, group)
    assert not clusters.in_sequence_pays(None, scattered[: clusters.IN_SEQUENCE_MIN_VERTICES - 1], group)
    monkeypatch.setattr(clusters, "lanes", lambda device: 1)
    assert not clusters.in_sequence_pays(None, scattered, group)


def _mesh_with_slivers(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A noisy sphere with slivers hung on some of its edges (a new vertex a
    hair off each edge's midpoint, or on its first end: zero area), faces
    with a repeated index and isolated vertices: the cluster kernels' 8-lane
    batches then hold slivers among ordinary faces, zero-area faces and
    partial batches."""
    vertices, faces = procedural_mesh(3000, seed=seed)
    rng = np.random.default_rng(seed)
    edges = faces[rng.choice(len(faces), 150, replace=False)][:, :2]
    offsets = rng.choice([1e-5, 1e-7], (len(edges), 1)) * vertices[edges[:, 0]]
    midpoints = vertices[edges].mean(axis=1) + offsets
    midpoints[::7] = vertices[edges[::7, 0]]
    tips = len(vertices) + np.arange(len(edges))
    slivers = np.column_stack([edges, tips])
    repeated = faces[:40].copy()
    repeated[:, 2] = repeated[:, 0]
    vertices = np.concatenate([vertices, midpoints, rng.standard_normal((5, 3))]).astype(np.float32)
    return vertices, np.concatenate([faces, slivers, repeated])


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_the_cpu_and_the_gpu_form_of_the_cluster_kernels_give_the_same_bits(weighting, queue, monkeypatch):
    """CLN_LANES 8 (what a CPU device runs: float8 terms and sums; with
    clang's shuffles, streaming stores and inline assembly, or with
    CLN_PORTABLE=1 in plain OpenCL C) and 1 (one triangle and one vertex per
    work-item, what a GPU runs, built here on the CPU) give the bits of the
    CSR rows kernel, for vertex normals and both corner rules."""
    vertices, faces = _mesh_with_slivers(seed=3)
    assert clusters.lanes(queue.device) == 8  # the tests' PoCL device is a CPU

    def results() -> list[np.ndarray]:
        topology = clnormals.Topology(faces, len(vertices))
        rows = clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)  # the first call
        out = [rows, clnormals.vertex_normals(vertices, topology, weighting=weighting, queue=queue)]
        assert constants_of(topology, queue.context).clusters() is not None
        for rule in clnormals.RULES:
            options = {"crease_angle": 30.0, "weighting": weighting, "rule": rule, "queue": queue}
            out.append(clnormals.corner_normals(vertices, topology, **options))
        return out

    cpu = results()
    assert np.array_equal(cpu[0], cpu[1])
    with monkeypatch.context() as patch:  # the CPU form as another compiler builds it
        with_clang = clusters._program
        patch.setattr(clusters, "_program", lambda *args, **defines: with_clang(*args, CLN_PORTABLE=1, **defines))
        portable = results()
    monkeypatch.setattr(clusters, "lanes", lambda device: 1)
    gpu = results()
    for a, b, c in zip(cpu, portable, gpu, strict=True):
        assert np.array_equal(a, b)
        assert np.array_equal(a, c)
    assert_matches_reference(cpu[1], vertices, faces, weighting)


def _device_normals(queue, topology, vertices: np.ndarray, weighting: str, method: str) -> np.ndarray:
    """The kernels of ``method`` on ``vertices`` as they are (the public
    calls rescale positions first; device frames are not rescaled)."""
    from clnormals.backends.opencl import vertex_normals as opencl_vertex_normals
    from clnormals.backends.opencl.device_topology import shared_workspace

    workspace = shared_workspace(topology, queue.context)
    if method == "clusters":
        constants_of(topology, queue.context).build_clusters(queue, vertices, weighting)
    flags = cl.mem_flags
    positions = cl.Buffer(queue.context, flags.READ_ONLY | flags.COPY_HOST_PTR, hostbuf=vertices)
    normals = cl.Buffer(queue.context, flags.READ_WRITE, vertices.nbytes)
    with workspace.lock:
        events = opencl_vertex_normals.enqueue_vertex_normals(
            queue, workspace, positions, normals, weighting=weighting, method=method
        )
        cl.wait_for_events(events)
    result = np.empty_like(vertices)
    cl.enqueue_copy(queue, result, normals)
    return result


@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_both_forms_normalize_sums_of_any_scale_alike(weighting, queue, monkeypatch):
    """The float8 normalization (CLN_LANES 8) rescales tiny and huge sums as
    the scalar one does: the rows kernel's bits at every scale of positions
    the kernels are given, from sums that underflow |s|^2 to those that
    overflow it."""
    base, faces = procedural_mesh(300, seed=4)
    topology = clnormals.Topology(faces, len(base))
    # the kernels' own range: |c|^2 (or the area sum's |s|^2) under- or
    # overflows outside it, which is why the public calls rescale first
    scales = (1e-40, 1e-22, 1e-17, 1e-8, 1.0, 1e8, 1e18)
    frames = [(base.astype(np.float64) * scale).astype(np.float32) for scale in scales]
    scales += ("non-finite",)  # sums with a NaN or an Inf: zero rows
    frames.append(base.copy())
    frames[-1][[0, 5, 9]] = [[np.nan, 0, 0], [np.inf, 0, 0], [3e38, 3e38, 3e38]]
    pairs = zip(scales, frames, strict=True)
    rows = {scale: _device_normals(queue, topology, frame, weighting, "rows") for scale, frame in pairs}
    for scale in (1e-17, 1.0, 1e18) if weighting == "area" else (1e-8, 1.0, 1e8):
        assert np.count_nonzero(rows[scale]) > 0.9 * rows[scale].size, scale
    # a fan of 8 faces whose finite area terms (~2.3e38 each) sum to Inf at its centre
    angles = np.linspace(0, 2 * np.pi, 9)[:-1]
    fan_frame = np.concatenate([[[0, 0, 0]], 1.8e19 * np.column_stack([np.cos(angles), np.sin(angles), 0 * angles])])
    fan_frame = fan_frame.astype(np.float32)
    fan = clnormals.Topology([[0, 1 + i, 1 + (i + 1) % 8] for i in range(8)], 9)
    fan_rows = _device_normals(queue, fan, fan_frame, weighting, "rows")
    if weighting == "area":
        assert np.array_equal(fan_rows[0], [0, 0, 0])  # an Inf sum gives a zero row
    for lanes in (8, 1):
        monkeypatch.setattr(clusters, "lanes", lambda device, lanes=lanes: lanes)
        for scale, frame in zip(scales, frames, strict=True):
            expected = rows[scale]
            assert np.array_equal(_device_normals(queue, topology, frame, weighting, "clusters"), expected), scale
        assert np.array_equal(_device_normals(queue, fan, fan_frame, weighting, "clusters"), fan_rows)


def _corner_stage_outputs(queue, topology, vertices, options) -> tuple[np.ndarray, np.ndarray]:
    """A corner call's stage-1 outputs, read from its workspace: each
    vertex's kind (0: every corner takes m) and m, by vertex (the cluster
    kernels leave both by sequence index: mapped back here)."""
    from clnormals.backends.opencl.device_topology import shared_workspace

    clnormals.corner_normals(vertices, topology, queue=queue, **options)
    layout = constants_of(topology, queue.context).clusters()  # built before a call that uses it
    workspace, n = shared_workspace(topology, queue.context), len(vertices)
    kinds = _read(queue, workspace.scratch("corner_kinds", n), np.uint8, n)
    smooth = _read(queue, workspace.scratch("corner_vertex_normals", 12 * n), np.float32, 3 * n).reshape(-1, 3)
    if layout is not None:
        sequence = _read(queue, layout.buffers["sequence"], np.int32, n)
        by_vertex, kinds_by_vertex = np.full_like(smooth, np.nan), np.full_like(kinds, 255)
        by_vertex[sequence], kinds_by_vertex[sequence] = smooth, kinds
        smooth, kinds = by_vertex, kinds_by_vertex
    return kinds, smooth


@pytest.mark.parametrize("rule", clnormals.RULES)
@pytest.mark.parametrize("weighting", WEIGHTINGS)
def test_corner_stage_shortcut_marks_only_vertices_whose_faces_are_near_m(weighting, rule, queue, monkeypatch):
    """Stage 1 marks a vertex "every corner takes m" from its terms' lengths
    (cln_lengths_keep_smooth) or else face by face.  On a sphere whose noise
    grows across it (smooth vertices, creased ones and all between), every
    vertex so marked has each face normal within half the crease angle of m
    (float64), and the first call (CSR rows), the layout's CPU form and its
    GPU form mark the same vertices with the same m."""
    sphere = trimesh.creation.icosphere(subdivisions=4)
    rng = np.random.default_rng(5)
    amplitude = 0.02 * (sphere.vertices[:, :1] + 1) / 2
    vertices = (sphere.vertices * (1 + amplitude * rng.standard_normal((len(sphere.vertices), 1)))).astype(np.float32)
    faces = sphere.faces
    options = {"crease_angle": 30.0, "weighting": weighting, "rule": rule}

    def stage_outputs() -> list[tuple[np.ndarray, np.ndarray]]:
        topology = clnormals.Topology(faces, len(vertices))
        first = _corner_stage_outputs(queue, topology, vertices, options)
        layout = _corner_stage_outputs(queue, topology, vertices, options)
        assert constants_of(topology, queue.context).clusters() is not None
        return [first, layout]

    outputs = stage_outputs()
    monkeypatch.setattr(clusters, "lanes", lambda device: 1)
    outputs += stage_outputs()
    kinds, smooth = outputs[0]
    for other_kinds, other_smooth in outputs[1:]:
        assert np.array_equal(other_kinds, kinds)
        assert np.array_equal(other_smooth[kinds == 0], smooth[kinds == 0])
    one = kinds == 0
    assert 0.2 < one.mean() < 0.98  # the premise: both kinds, in numbers
    corners = vertices.astype(np.float64)[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    unit = cross / np.linalg.norm(cross, axis=1, keepdims=True)
    half = np.radians(options["crease_angle"] / 2)
    for k in range(3):
        marked = one[faces[:, k]]
        cosines = np.einsum("ij,ij->i", unit[marked], smooth[faces[marked, k]].astype(np.float64))
        worst = np.degrees(np.arccos(cosines.min()))
        assert cosines.min() > np.cos(half + 1e-6), f"a marked vertex has a face {worst:.3f}° off m"


def _bowties(n: int, seed: int, fan: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """n nearly flat bowties, in a random vertex order: each a centre vertex
    with two fans of ``fan`` faces (opposite sides, tilted ~6° apart) that
    meet only there, so its links do not connect its corners although all
    its faces lie within 15° of its smooth normal."""
    rng = np.random.default_rng(seed)
    vertices, faces = [], []
    spread = np.linspace(-40, 40, fan + 1)
    angles = np.radians([spread, 180 + spread])
    for b in range(n):
        centre = np.array([b % 10, b // 10, 0.0]) * 3.0
        base = len(vertices)
        vertices.append(centre)
        for side, tilt in ((0, 0.05), (1, -0.05)):
            for a in angles[side]:
                vertices.append(centre + np.array([np.cos(a), np.sin(a), tilt * np.cos(a)]))
            first = base + 1 + (fan + 1) * side
            faces += [[base, first + j, first + j + 1] for j in range(fan)]
    vertices, faces = np.asarray(vertices, np.float32), np.asarray(faces, np.int32)
    shuffle = rng.permutation(len(vertices))
    return np.ascontiguousarray(vertices[shuffle]), np.argsort(shuffle).astype(np.int32)[faces]


def _double_cones(n: int, seed: int, rings: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """n apexes, each shared by two closed shallow cones of rings[0] and
    rings[1] faces (one fan each, meeting only at the apex; tilted ~7°
    apart), in a random vertex order: every face within 15° of the apex's
    smooth normal."""
    rng = np.random.default_rng(seed)
    vertices, faces = [], []
    for b in range(n):
        apex = np.array([b % 10, b // 10, 0.0]) * 4.0
        base = len(vertices)
        vertices.append(apex)
        first = base + 1
        for size, radius, tilt in ((rings[0], 1.0, 0.06), (rings[1], 1.5, -0.06)):
            for j in range(size):
                a = 2 * np.pi * (j + 0.3) / size
                x, y = radius * np.cos(a), radius * np.sin(a)
                vertices.append(apex + np.array([x, y, -0.05 + tilt * x]))
            faces += [[base, first + j, first + (j + 1) % size] for j in range(size)]
            first += size
    vertices, faces = np.asarray(vertices, np.float32), np.asarray(faces, np.int32)
    shuffle = rng.permutation(len(vertices))
    return np.ascontiguousarray(vertices[shuffle]), np.argsort(shuffle).astype(np.int32)[faces]


@pytest.mark.parametrize("rings", [(6, 4), (4, 6)])
def test_a_near_vertex_of_two_closed_fans_keeps_them_apart(rings, queue):
    """Fan rule: an apex of 10 corners in two closed fans, all near its
    smooth normal, is not one fan (cln_one_fan: a walk back to its start
    is one ring, whichever ring it starts in): each fan keeps its own
    normal, as the reference has it; the cone rule gives every corner m."""
    vertices, faces = _double_cones(30, seed=9, rings=rings)
    for rule in clnormals.RULES:
        topology = clnormals.Topology(faces, len(vertices))
        options = {"crease_angle": 30.0, "rule": rule, "queue": queue}
        results = [clnormals.corner_normals(vertices, topology, **options) for _ in "ab"]
        assert constants_of(topology, queue.context).clusters() is not None
        assert np.array_equal(*results)
        assert_corners_match_reference(results[1], vertices, faces, 30.0, "area", rule)
        per_apex = sum(rings)
        split = angles_deg(results[1][0::per_apex, 0], results[1][rings[0] :: per_apex, 0])
        assert split.min() > 1.0 if rule == "fan" else split.max() == 0.0, (rule, split.min(), split.max())


@pytest.mark.parametrize("fan", [3, 4])
def test_fan_rule_reads_each_vertexs_own_links_on_the_layout(fan, queue, monkeypatch):
    """The fan rule's cluster kernels read whether a vertex's links connect
    its corners by sequence index (sequence_connected): at bowtie centres in
    a shuffled order the layout's CPU and GPU forms split the two fans as
    the reference does, with the first call's (CSR rows) bits.  Centres of
    8 corners (two fans of 4) take the loop kernel, whose one walk around a
    near vertex (cln_one_fan) must not take them for one fan."""
    vertices, faces = _bowties(60, seed=8, fan=fan)
    options = {"crease_angle": 30.0, "rule": "fan"}
    results = []
    for cpu_form in (True, False):
        if not cpu_form:
            monkeypatch.setattr(clusters, "lanes", lambda device: 1)
        topology = clnormals.Topology(faces, len(vertices))
        first = clnormals.corner_normals(vertices, topology, queue=queue, **options)
        on_layout = clnormals.corner_normals(vertices, topology, queue=queue, **options)
        assert constants_of(topology, queue.context).clusters() is not None
        assert_corners_match_reference(on_layout, vertices, faces, 30.0, "area", "fan")
        assert np.array_equal(first, on_layout)
        results.append(on_layout)
    assert np.array_equal(*results)
    # the premise: the two fans of each centre get normals a few degrees apart
    centre = faces[:, 0]
    split = angles_deg(results[0][0 :: 2 * fan, 0], results[0][fan :: 2 * fan, 0])
    assert np.all(centre[0 :: 2 * fan] == centre[fan :: 2 * fan]) and split.min() > 2.0


def _union_jack(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of squares, each cut by the diagonal that makes every
    other vertex a centre of 8 faces (more than SLOTS), with noise that
    grows across the grid: from nearly flat to creased."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0 : n + 1, 0 : n + 1].astype(np.float64)
    noise = 0.4 * (x / n) ** 2 * rng.standard_normal(x.shape)
    vertices = np.stack([x.ravel(), y.ravel(), noise.ravel()], axis=1).astype(np.float32)
    index = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    faces = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = index[i, j], index[i, j + 1], index[i + 1, j + 1], index[i + 1, j]
            faces += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
    return vertices, np.asarray(faces, np.int32)


@pytest.mark.parametrize("rule", clnormals.RULES)
def test_smooth_vertices_of_many_corners_take_m_without_the_loop(rule, queue, monkeypatch):
    """A vertex of more than SLOTS corners whose faces all lie within half
    the crease angle of m takes m at every corner: stage 1 marks it so, by
    the lengths bound or face by face, and the loop kernel skips it (the
    fan rule once one walk shows its corners form one fan).
    The first call (CSR rows) and the layout's two forms agree on the kinds
    and the bits, and every result matches the reference."""
    vertices, faces = _union_jack(40, seed=3)
    options = {"crease_angle": 30.0, "rule": rule}
    topology = clnormals.Topology(faces, len(vertices))
    many = np.flatnonzero(np.bincount(faces.ravel(), minlength=len(vertices)) > clnormals.topology.SLOTS)
    assert many.size > 300
    outputs, results = [], []
    for cpu_form in (True, False):
        if not cpu_form:
            monkeypatch.setattr(clusters, "lanes", lambda device: 1)
        topology = clnormals.Topology(faces, len(vertices))
        for _ in range(2):  # the first call from the CSR rows, the second on the layout
            outputs.append(_corner_stage_outputs(queue, topology, vertices, options))
            results.append(clnormals.corner_normals(vertices, topology, queue=queue, **options))
        assert constants_of(topology, queue.context).clusters() is not None
    kinds = outputs[0][0]
    assert all(np.array_equal(k, kinds) for k, _ in outputs[1:])
    assert all(np.array_equal(r, results[0]) for r in results[1:])
    assert_corners_match_reference(results[0], vertices, faces, 30.0, "area", rule)
    # cone rule: m at once (kind 0); fan rule: near, left to one walk in the loop kernel (kind 3)
    assert set(np.unique(kinds[many])) == ({0, 2} if rule == "cone" else {2, 3})
    one = kinds[many] != 2
    assert 0.2 < one.mean() < 0.9  # the premise: both kinds among them
    # their corners carry the vertex normals' bits (every one is inside the grid: one fan)
    smooth = clnormals.vertex_normals(vertices, topology, queue=queue)
    for k in range(3):
        at = np.isin(faces[:, k], many[one])
        assert np.array_equal(results[0][at, k], smooth[faces[at, k]])


@pytest.mark.parametrize("rule", clnormals.RULES)
def test_corner_normals_of_listed_vertices(rule, queue):
    """Vertices no cluster takes (a face repeated 300 times) get CLN_LOOP at
    their sequence index (corner_kinds_listed, through the rank) and the
    loop kernel's corners: the reference's, and the first call's bits."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    vertices = sphere.vertices.astype(np.float32)
    faces = np.vstack([sphere.faces, np.repeat(sphere.faces[:1], 300, axis=0)]).astype(np.int32)
    topology = clnormals.Topology(faces, len(vertices))
    options = {"crease_angle": 30.0, "rule": rule}
    first = clnormals.corner_normals(vertices, topology, queue=queue, **options)
    kinds, _ = _corner_stage_outputs(queue, topology, vertices, options)
    layout = constants_of(topology, queue.context).clusters()
    assert layout is not None and layout.n_listed >= 3
    listed = _read(queue, layout.buffers["listed"], np.int32, layout.n_listed)
    assert np.all(kinds[listed] == 2)
    on_layout = clnormals.corner_normals(vertices, topology, queue=queue, **options)
    assert np.array_equal(first, on_layout)
    assert_corners_match_reference(on_layout, vertices, faces, 30.0, "area", rule)


# -- the range check on the device (backends/opencl/range_check.py) --------------------------


def _host_checks(monkeypatch) -> list[int]:
    """A list that grows by one each time the host checks positions' range."""
    calls = []
    check = validate.sum_of_squares
    monkeypatch.setattr(validate, "sum_of_squares", lambda flat: calls.append(flat.size) or check(flat))
    return calls


def _check_on_the_device(monkeypatch, lanes: int) -> None:
    """The cluster kernels in the form ``lanes``, checking positions of any
    number of vertices (these meshes are below DEVICE_CHECK_VERTICES)."""
    monkeypatch.setattr(clusters, "lanes", lambda device: lanes)
    monkeypatch.setattr(range_check, "DEVICE_CHECK_VERTICES", 1)


def _fan_with_an_isolated_vertex() -> tuple[np.ndarray, np.ndarray]:
    """_fan(600) (its centre is listed) and one vertex of no face after it."""
    vertices, faces = _fan(600)
    return np.vstack([vertices, [[0.5, -0.25, 2.0]]]).astype(np.float32), faces


def _layout_built(queue, vertices, faces, reorder=None) -> clnormals.Topology:
    topology = clnormals.Topology(faces, len(vertices), reorder=reorder)
    clnormals.vertex_normals(vertices, topology, method="clusters", queue=queue)  # host-checked; builds the layout
    assert constants_of(topology, queue.context).clusters() is not None
    return topology


# name -> (the public call, the backend's host-checked call) of each operation the check serves
CHECKED_CALLS = {
    "vertex": (
        lambda v, t, w, q, out=None: clnormals.vertex_normals(v, t, weighting=w, queue=q, out=out),
        lambda v, t, w, q: OpenCL(q).vertex_normals(v, t, w, method="clusters", out=np.empty_like(v)),
    ),
    **{
        rule: (
            lambda v, t, w, q, out=None, rule=rule: clnormals.corner_normals(
                v, t, crease_angle=30.0, weighting=w, rule=rule, queue=q, out=out
            ),
            lambda v, t, w, q, rule=rule: OpenCL(q).corner_normals(
                v, t, 30.0, w, rule, out=np.empty((t.n_faces, 3, 3), np.float32)
            ),
        )
        for rule in clnormals.RULES
    },
}


@pytest.mark.parametrize("lanes", [8, 1])
@pytest.mark.parametrize("reorder", [None, "rcm"])
@pytest.mark.parametrize("weighting", WEIGHTINGS)
@pytest.mark.parametrize("operation", sorted(CHECKED_CALLS))
def test_positions_checked_on_the_device_keep_the_bits_of_the_host_check(
    operation, weighting, reorder, lanes, queue, monkeypatch
):
    """Once the layout is built, float32 positions go to the cluster kernel
    unchecked and it reports each cluster's largest |coordinate|.  In range
    the host does not look at them and the bits are the host-checked
    call's; outside SAFE_MAGNITUDE (and all zero) the host's check runs
    after the kernel's, scales them, and the bits are again its own.  Below
    DEVICE_CHECK_VERTICES, and for corner normals on a reordered Topology
    (whose stage 1 is not on the layout), the host checks them first."""
    public, host_checked = CHECKED_CALLS[operation]
    _check_on_the_device(monkeypatch, lanes)
    base, faces = procedural_mesh(3000, seed=31)  # with isolated vertices
    frames = {scale: (base.astype(np.float64) * scale).astype(np.float32) for scale in (1.0, 2.0**40, 2.0**-20, 0.0)}
    topology = _layout_built(queue, base, faces, reorder)
    on_the_device = operation == "vertex" or reorder is None
    got = {}
    for scale, frame in frames.items():
        expected = host_checked(validate.positions(frame)[0], topology, weighting, queue)
        calls = _host_checks(monkeypatch)
        got[scale] = public(frame, topology, weighting, queue)
        assert np.array_equal(got[scale], expected), scale
        in_range = 2.0**-6 <= float(np.abs(frame).max()) <= 2.0**29
        assert (calls == []) == (on_the_device and (in_range or scale == 0.0)), scale
        monkeypatch.undo()
        _check_on_the_device(monkeypatch, lanes)
    if operation == "vertex":
        assert_matches_reference(got[1.0], frames[1.0], faces, weighting)
    else:
        assert_corners_match_reference(got[1.0], frames[1.0], faces, 30.0, weighting, operation)
    monkeypatch.setattr(range_check, "DEVICE_CHECK_VERTICES", len(base) + 1)
    calls = _host_checks(monkeypatch)
    assert np.array_equal(public(frames[1.0], topology, weighting, queue), got[1.0])
    assert len(calls) == 1


@pytest.mark.parametrize("in_sequence", [False, True])
@pytest.mark.parametrize("lanes", [8, 1])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["face vertex", "vertex of no face", "listed vertex"])
@pytest.mark.parametrize("operation", sorted(CHECKED_CALLS))
def test_a_non_finite_position_is_caught_after_the_kernel(
    operation, where, value, lanes, in_sequence, queue, monkeypatch
):
    """A value the cluster kernel reads (an owned vertex, with faces or
    none) or the host reads (a listed vertex, owned by no cluster) that is
    not finite fails the device's check: the host's check then raises its
    usual error, naming the row (``out`` is written by then).  Also where
    the vertex kernel reads the positions brought to sequence order first
    (works_in_sequence)."""
    public, host_checked = CHECKED_CALLS[operation]
    _check_on_the_device(monkeypatch, lanes)
    vertices, faces = _fan_with_an_isolated_vertex()
    topology = _layout_built(queue, vertices, faces)
    layout = constants_of(topology, queue.context).clusters()
    layout.works_in_sequence = in_sequence
    row = {"face vertex": 7, "vertex of no face": len(vertices) - 1, "listed vertex": 0}[where]
    assert (row in layout.listed) == (where == "listed vertex")
    frame = vertices.copy()
    frame[row, 1] = value
    calls = _host_checks(monkeypatch)
    with pytest.raises(ValueError, match=f"vertices must be finite; row {row} is "):
        public(frame, topology, "area", queue)
    assert len(calls) == 1  # after the device's check, not instead of it
    calls.clear()  # and the next good frame is checked on the device again
    expected = host_checked(vertices, topology, "area", queue)
    assert np.array_equal(public(vertices, topology, "area", queue), expected)
    assert calls == []
