"""OpenCL: per-face unit normals, areas and corner weights (kernels/face_normals.cl)."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ...topology import Topology
from ...validate import WEIGHTINGS
from . import buffers
from .programs import kernels


def enqueue_face_normals(
    queue: cl.CommandQueue,
    positions: cl.Buffer,
    faces: cl.Buffer,
    n_faces: int,
    normals: cl.Buffer,
    areas: cl.Buffer,
    corner_weights: cl.Buffer | None,
    *,
    weighting: str,
    packed_positions: bool,
    wait_for=None,
) -> cl.Event:
    """Enqueue ``face_normals`` (kernels/face_normals.cl) on device buffers.

    positions: (V * 3) float packed if ``packed_positions`` else (V,) float4;
    faces: (F * 3) int32; outputs normals (F * 3) float32, areas (F,) float32,
    corner_weights (F * 3) float32 for "angle" and "max" (None for the others).
    """
    kernel = kernels(
        queue.context,
        "face_normals.cl",
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_PACKED_POSITIONS=int(packed_positions),
    )["face_normals"]
    buffers.poison(queue, normals, 12 * n_faces)
    buffers.poison(queue, areas, 4 * n_faces)
    weights = corner_weight_arguments(weighting, corner_weights)
    for buffer in weights:
        buffers.poison(queue, buffer, 12 * n_faces)
    return buffers.launch(
        kernel, queue, n_faces, positions, faces, normals, areas, *weights, np.int32(n_faces), wait_for=wait_for
    )


def corner_weight_arguments(weighting: str, corner_weights: cl.Buffer | None) -> tuple[cl.Buffer, ...]:
    """The corner-weights kernel argument: present for the weightings with
    per-corner weights only (CLN_CORNER_WEIGHTS_PARAMETER in clnormals.h)."""
    return (corner_weights,) if weighting in ("angle", "max") else ()


def face_normals(
    vertices: np.ndarray,
    topology: Topology,
    *,
    queue: cl.CommandQueue,
    out: np.ndarray | None = None,
    areas_out: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and areas on OpenCL.

    Parameters
    ----------
    vertices : (V, 3) float32, validated
    topology : Topology (its caller-order faces are used)
    out : (F, 3) float32 array to write the normals into, validated; or None
    areas_out : (F,) float32 array to write the areas into, validated; or None

    Returns
    -------
    normals : (F, 3) float32; (0, 0, 0) for zero-area faces
    areas : (F,) float32
    """
    n_faces = topology.n_faces
    normals = np.empty((n_faces, 3), np.float32) if out is None else out
    areas = np.empty(n_faces, np.float32) if areas_out is None else areas_out
    if n_faces == 0:
        return normals, areas
    positions, uploaded = buffers.upload(queue, vertices)
    faces, faces_uploaded = buffers.upload(queue, topology.faces)
    normal_output = buffers.HostOutput(queue, normals)
    area_output = buffers.HostOutput(queue, areas)
    event = enqueue_face_normals(
        queue,
        positions,
        faces,
        n_faces,
        normal_output.buffer,
        area_output.buffer,
        None,
        weighting="area",
        packed_positions=True,
        wait_for=(uploaded or []) + (faces_uploaded or []) or None,
    )
    return normal_output.fetch([event]), area_output.fetch([event])
