"""OpenCL: sphere and implicit-surface normals, normal transforms and
concavity signs (kernels/approximate.cl, implicit_normals.cl,
concavity_signs.cl).  Each function prepares what its kernel needs
(quantized points, scaled cofactors, generated source) itself."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ... import concavity, implicit
from ...topology import Topology
from .. import numpy as specification
from . import buffers
from .programs import KernelBuildError, kernels


def sphere_normals(
    vertices: np.ndarray, center: np.ndarray, signs, *, queue: cl.CommandQueue, out: np.ndarray | None = None
) -> np.ndarray:
    """vertices (V, 3) float32, center (3,), signs (V,) int8 or None -> (V, 3) float32."""
    n_vertices = len(vertices)
    result = np.empty((n_vertices, 3), np.float32) if out is None else out
    if n_vertices == 0:
        return result
    kernel = kernels(queue.context, "approximate.cl")["sphere_normals"]
    signs_buffer = buffers.constant(queue.context, signs if signs is not None else np.ones(1, np.int8))
    cx, cy, cz = (np.float32(c) for c in center)
    return _per_vertex(queue, kernel, vertices, signs_buffer, result, cx, cy, cz, np.int32(signs is not None))


def transform_normals(
    normals: np.ndarray, matrices: np.ndarray, *, queue: cl.CommandQueue, out: np.ndarray | None = None
) -> np.ndarray:
    """normals (V, 3) or (K, V, 3) float32, matrices (K, 3, 3) float64 ->
    (K, V, 3) float32, row k v = normalize(C_k n) with C_k the cofactor
    matrix of M_k, scaled by 1 / max |C_k| (a direction does
    not change) so that float32 cannot overflow."""
    n_instances = len(matrices)
    per_instance = normals.ndim == 3
    n_vertices = normals.shape[-2]
    result = np.empty((n_instances, n_vertices, 3), np.float32) if out is None else out
    if n_vertices == 0 or n_instances == 0:
        return result
    cofactors = specification.cofactors(matrices)
    largest = np.abs(cofactors).max(axis=(1, 2), keepdims=True)
    scaled = np.divide(cofactors, largest, out=np.zeros_like(cofactors), where=largest > 0)
    kernel = kernels(queue.context, "approximate.cl")["transform_normals"]
    source, uploaded = buffers.upload(queue, np.ascontiguousarray(normals))
    matrix_buffer = buffers.constant(queue.context, np.ascontiguousarray(scaled, np.float32))
    output = buffers.HostOutput(queue, result)
    buffers.poison(queue, output.buffer, 12 * n_instances * n_vertices)
    local = buffers.fitting_local_size(kernel, queue.device)
    event = buffers.launch(
        kernel,
        queue,
        (-(-n_vertices // local) * local, n_instances),
        source,
        matrix_buffer,
        output.buffer,
        np.int32(per_instance),
        np.int32(n_vertices),
        local_size=(local, 1),
        wait_for=uploaded,
    )
    return output.fetch([event])


def implicit_normals(
    vertices: np.ndarray,
    surface: implicit.Surface,
    step: float,
    *,
    queue: cl.CommandQueue,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """vertices (V, 3) float32 -> (V, 3) float32 normalized gradients of the
    surface's expression; its program is built once per expression (cached)."""
    prefix, values = implicit.source(surface.f, surface.grad, surface.params)
    try:
        kernel = kernels(queue.context, "implicit_normals.cl", prefix=prefix)["implicit_normals"]
    except KernelBuildError as error:
        expression = f"f = {surface.f!r}" + ("" if surface.grad is None else f", grad = {surface.grad!r}")
        names = ", ".join(surface.params) or "none"
        raise implicit.ImplicitExpressionError(
            f"the implicit expression does not compile ({expression}; parameters: {names}):\n{error}"
        ) from None
    n_vertices = len(vertices)
    result = np.empty((n_vertices, 3), np.float32) if out is None else out
    if n_vertices == 0:
        return result
    constants = buffers.constant(queue.context, values)
    return _per_vertex(queue, kernel, vertices, constants, result, np.float32(step))


def concavity_signs(
    vertices: np.ndarray,
    topology: Topology,
    center: np.ndarray,
    *,
    queue: cl.CommandQueue,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """vertices (V, 3) float32, center (3,) float64 -> (V,) int8 signs, on
    the mesh quantized as clnormals.concavity defines."""
    n_vertices = len(vertices)
    result = np.empty(n_vertices, np.int8) if out is None else out
    if n_vertices == 0:
        return result
    faces = topology.faces
    grid_points, grid_center = concavity.quantize(vertices, center)
    corners = grid_points[faces]
    inside = concavity.center_inside(grid_center, corners, faces)
    kernel = kernels(queue.context, "concavity_signs.cl")["concavity_signs"]
    points, uploaded = buffers.upload(queue, np.ascontiguousarray(grid_points, np.int32))
    corner_buffer = buffers.constant(queue.context, np.ascontiguousarray(corners, np.int32).reshape(-1))
    face_buffer = buffers.constant(queue.context, np.ascontiguousarray(faces, np.int32).reshape(-1))
    output = buffers.HostOutput(queue, result)
    buffers.poison(queue, output.buffer, n_vertices, np.zeros(1, np.int8))  # 0 is no valid sign
    cx, cy, cz = (np.int32(c) for c in grid_center)
    event = buffers.launch(
        kernel,
        queue,
        n_vertices,
        points,
        corner_buffer,
        face_buffer,
        output.buffer,
        cx,
        cy,
        cz,
        np.int32(inside),
        np.int32(len(faces)),
        np.int32(n_vertices),
        wait_for=uploaded,
    )
    return output.fetch([event])


def _per_vertex(queue: cl.CommandQueue, kernel: cl.Kernel, vertices: np.ndarray, table: cl.Buffer, result, *scalars):
    """Run a kernel of the form ``(positions, table, normals, *scalars,
    n_vertices)``, one work-item per vertex, into ``result`` (V, 3) float32."""
    n_vertices = len(vertices)
    positions, uploaded = buffers.upload(queue, vertices)
    output = buffers.HostOutput(queue, result)
    buffers.poison(queue, output.buffer, 12 * n_vertices)
    event = buffers.launch(
        kernel, queue, n_vertices, positions, table, output.buffer, *scalars, np.int32(n_vertices), wait_for=uploaded
    )
    return output.fetch([event])
