"""Scale and offset sweep (docs/algorithms.md, "Scale and offset"): every
shared mesh, fitted into a unit box, moved 0 to 1e12 of its extents from the
origin and scaled by 1e-38 to 1e38, through ``vertex_normals`` (OpenCL).

Each cell gives two maxima over the vertices with kappa <= 100 (degrees):
the accuracy rule (against the float64 reference on the same centred,
rounded positions: validate.positions) / against the reference's normals of
the unmoved, unscaled mesh (what float64 input can still promise: at 1e12
extents float64 itself keeps only ~1e-4 of the extent).  Then the cost of
the check that chooses the frame, at the largest standard size.

    python benchmarks/scale_offset.py [--weighting area] [--quick]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import trimesh

import clnormals
from clnormals import metrics, validate

try:
    from benchmarks.common import SHARED_MESHES, interleaved_seconds, machine, standard_mesh
except ImportError:
    from common import SHARED_MESHES, interleaved_seconds, machine, standard_mesh

SCALES = (1e-38, 1e-30, 1e-20, 1e-10, 1.0, 1e10, 1e20, 1e30, 1e38)
OFFSETS = (0.0, 1e3, 1e6, 1e9, 1e12)
DIRECTION = np.array([1.0, -0.7, 0.4])


def moved(vertices: np.ndarray, scale: float, offset: float) -> np.ndarray:
    """float64 vertices fitted into a unit box, moved ``offset`` extents
    along DIRECTION, then scaled (as tests/test_scale_offset.py)."""
    vertices = np.asarray(vertices, np.float64)
    unit = (vertices - vertices.min(axis=0)) / float(np.ptp(vertices, axis=0).max())
    return (unit + offset * DIRECTION) * scale


def meshes(quick: bool):
    yield "icosphere(4)", trimesh.creation.icosphere(subdivisions=4)
    paths = sorted(SHARED_MESHES.glob("*.obj")) if SHARED_MESHES.is_dir() else []
    for path in paths[:2] if quick else paths:
        yield path.name, trimesh.load(path, process=False, force="mesh")


def sweep(weighting: str, quick: bool) -> tuple[list[str], float]:
    lines = [
        "| mesh | scale | " + " | ".join(f"offset {offset:g}" for offset in OFFSETS) + " |",
        "|---|---|" + "---|" * len(OFFSETS),
    ]
    worst = 0.0
    for name, mesh in meshes(quick):
        faces = np.asarray(mesh.faces)
        original = clnormals.vertex_normals(moved(mesh.vertices, 1.0, 0.0), faces, weighting=weighting, backend="numpy")
        kappa = metrics.condition_numbers(moved(mesh.vertices, 1.0, 0.0), faces, weighting)
        for scale in SCALES if not quick else SCALES[::4]:
            cells = []
            for offset in OFFSETS:
                given = moved(mesh.vertices, scale, offset)
                normals = clnormals.vertex_normals(given, faces, weighting=weighting)
                positions, _ = validate.positions(given)
                rule = metrics.agreement(normals, positions, faces, weighting)
                nan = int(np.isnan(normals).sum())
                worst = max(worst, rule["max_deg"])
                versus = float(metrics.angles_deg(normals[kappa <= 100], original[kappa <= 100]).max())
                cells.append(f"{rule['max_deg']:.1e} / {versus:.1e}" + (f" ({nan} NaN)" if nan else ""))
            lines.append(f"| {name} | {scale:g} | " + " | ".join(cells) + " |")
    return lines, worst


def frame_check_cost() -> list[str]:
    """validate.positions against a bare float32 conversion, 2.22M vertices."""
    _, vertices, _ = standard_mesh("bunny-sub3")
    float64 = np.asarray(vertices, np.float64)
    float32 = float64.astype(np.float32)
    far = float64 + 6.4e9
    calls = {
        "float64: astype(float32) alone": (lambda: float64.astype(np.float32), 15),
        "float64: validate.positions": (lambda: validate.positions(float64), 15),
        "float64 6.4e9 from the origin: validate.positions (centred)": (lambda: validate.positions(far), 15),
        "float32: validate.positions (one dot product)": (lambda: validate.positions(float32), 15),
        "float32 x 2^-100: validate.positions (scaled)": (
            lambda: validate.positions(float32 * np.float32(2.0**-100)),
            15,
        ),
    }
    seconds = interleaved_seconds(calls, rounds=15)
    lines = ["| 2.22M vertices | median ms |", "|---|---|"]
    lines += [f"| {name} | {1e3 * float(np.median(times)):.1f} |" for name, times in seconds.items()]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weighting", default="area", choices=clnormals.WEIGHTINGS)
    parser.add_argument("--quick", action="store_true", help="two shared meshes, three scales")
    args = parser.parse_args()
    print(json.dumps(machine(), default=str))
    lines, worst = sweep(args.weighting, args.quick)
    print(f"\nweighting {args.weighting}; each cell: rule max deg / max deg vs the unmoved mesh (kappa <= 100)\n")
    print("\n".join(lines))
    print(f"\nworst against the rule: {worst:.2e} deg (the rule's bound: 0.01 deg)\n")
    print("\n".join(frame_check_cost()))


if __name__ == "__main__":
    main()
