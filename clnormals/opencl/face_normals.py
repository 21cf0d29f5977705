"""OpenCL stage: per-face unit normals, areas and corner weights."""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from ..validate import WEIGHTINGS
from . import buffers
from .programs import kernels


def enqueue_face_normals(
    queue: cl.CommandQueue,
    positions: cl.Buffer,
    faces: cl.Buffer,
    n_faces: int,
    normals: cl.Buffer,
    areas: cl.Buffer,
    corner_weights: cl.Buffer,
    *,
    weighting: str,
    packed_positions: bool,
    wait_for=None,
) -> cl.Event:
    """Enqueue ``face_normals`` (kernels/face_normals.cl) on device buffers.

    positions: (V * 3) float packed if ``packed_positions`` else (V,) float4;
    faces: (F * 3) int32; outputs normals (F * 3) float32, areas (F,) float32,
    corner_weights (F * 3) float32 (written for "angle" and "max" only).
    """
    kernel = kernels(
        queue.context,
        "face_normals.cl",
        ("face_normals",),
        CLN_WEIGHTING=WEIGHTINGS.index(weighting),
        CLN_PACKED_POSITIONS=int(packed_positions),
    )["face_normals"]
    buffers.poison(queue, normals, 12 * n_faces)
    buffers.poison(queue, areas, 4 * n_faces)
    if weighting in ("angle", "max"):  # otherwise corner_weights may be a placeholder
        buffers.poison(queue, corner_weights, 12 * n_faces)
    return buffers.launch(
        kernel, queue, n_faces, positions, faces, normals, areas, corner_weights, np.int32(n_faces), wait_for=wait_for
    )


def face_normals(vertices: np.ndarray, faces: np.ndarray, *, queue: cl.CommandQueue) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and areas on OpenCL.

    Parameters
    ----------
    vertices : (V, 3) float32, validated
    faces : (F, 3) int32, validated

    Returns
    -------
    normals : (F, 3) float32; (0, 0, 0) for zero-area faces
    areas : (F,) float32
    """
    n_faces = faces.shape[0]
    if n_faces == 0:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    positions = buffers.upload(queue, vertices)
    face_buffer = buffers.upload(queue, faces)
    normals = buffers.HostResult(queue, (n_faces, 3))
    areas = buffers.HostResult(queue, (n_faces,))
    unused_weights = cl.Buffer(queue.context, cl.mem_flags.WRITE_ONLY, 16)
    event = enqueue_face_normals(
        queue,
        positions,
        face_buffer,
        n_faces,
        normals.buffer,
        areas.buffer,
        unused_weights,
        weighting="area",
        packed_positions=True,
    )
    return normals.fetch([event]), areas.fetch([event])
