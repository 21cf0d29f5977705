"""Accuracy report: every real mesh (../shared/meshes) and procedural mesh,
every weighting and kernel path, against the float64 reference on the same
float32 positions (the accuracy rule of docs/algorithms.md: max over vertices with kappa <= 100,
p99, and whether zero rows agree).

    python benchmarks/accuracy.py
"""

from __future__ import annotations

import numpy as np
import trimesh

import clnormals
from clnormals import metrics

try:
    from benchmarks.common import SHARED_MESHES
except ImportError:
    from common import SHARED_MESHES

LAYOUTS = [
    ("clusters", None),
    ("clusters", "rcm"),
    ("ring", None),
    ("ring", "rcm"),
    ("fused", None),
    ("fused", "rcm"),
    ("gather", None),
]


def meshes():
    yield "icosphere(5)", trimesh.creation.icosphere(subdivisions=5)
    yield "torus", trimesh.creation.torus(1.0, 0.3, major_sections=256, minor_sections=64)
    for path in sorted(SHARED_MESHES.glob("*.obj")) if SHARED_MESHES.is_dir() else []:
        yield path.name, trimesh.load(path, process=False, force="mesh")


def main() -> None:
    print("| mesh | V | weighting | path | max deg (kappa<=100) | p99 deg | well-conditioned | zero mismatch | NaN |")
    print("|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for name, mesh in meshes():
        vertices = mesh.vertices.astype(np.float32)
        for weighting in clnormals.WEIGHTINGS:
            for method, reorder in LAYOUTS:
                topology = clnormals.Topology(mesh.faces, len(vertices), reorder=reorder)
                normals = clnormals.vertex_normals(vertices, topology, weighting=weighting, method=method)
                check = metrics.agreement(normals, vertices, mesh.faces, weighting)
                worst = max(worst, check["max_deg"])
                print(
                    f"| {name} | {len(vertices):,} | {weighting} | {method}{', rcm' if reorder else ''} | "
                    f"{check['max_deg']:.2e} | {check['p99_deg']:.2e} | {check['well_conditioned']:,} | "
                    f"{check['zero_mismatch']} | {int(np.isnan(normals).sum())} |"
                )
    print(f"\nworst max error: {worst:.2e} deg")


if __name__ == "__main__":
    main()
