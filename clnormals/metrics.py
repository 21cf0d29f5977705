"""How close normals are to the specification: angles between rows, the
condition number of a vertex's sum, and the accuracy rule of
docs/algorithms.md measured against the numpy backend.

Used by the demo, the command, ``approximation_error``, the benchmarks and
the tests; nothing here defines an algorithm.
"""

from __future__ import annotations

import numpy as np

from .backends import numpy as specification


def angles_deg(a, b) -> np.ndarray:
    """(n,) float64 angle in degrees between the rows of (n, 3) arrays a and b
    (atan2, never acos; 0 against a zero row)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)))


def condition_numbers(vertices, topology, weighting: str = "area") -> np.ndarray:
    """(V,) float64 kappa = sum|w n| / |sum w n| of each vertex's sum; inf
    where the sum is zero.  topology: a Topology or (F, 3) int faces."""
    sums, magnitudes = specification.vertex_normal_sums(vertices, topology, weighting)
    norms = np.linalg.norm(sums, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(norms > 0, magnitudes / norms, np.inf)


def agreement(normals, vertices, topology, weighting: str = "area", kappa_max: float = 100.0) -> dict:
    """Angular error of (V, 3) ``normals`` against the specification
    (docs/algorithms.md, the accuracy rule).

    The specification runs in float64 on the same float32-rounded
    ``vertices``.  Errors are measured at vertices whose sum is well
    conditioned (kappa <= kappa_max); ``zero_mismatch`` counts vertices where
    exactly one of the two is the zero vector.

    Returns
    -------
    dict with max_deg, p99_deg, mean_deg (over well-conditioned vertices),
    well_conditioned (count), vertices (count), zero_mismatch (count)
    """
    vertices64 = np.asarray(vertices, np.float32).astype(np.float64)
    expected = specification.vertex_normals(vertices64, topology, weighting)
    kappa = condition_numbers(vertices64, topology, weighting)
    good = kappa <= kappa_max
    error = angles_deg(np.asarray(normals)[good], expected[good])
    zero = ~np.any(np.asarray(normals) != 0, axis=1)
    return {
        "max_deg": float(error.max()) if error.size else 0.0,
        "p99_deg": float(np.percentile(error, 99)) if error.size else 0.0,
        "mean_deg": float(error.mean()) if error.size else 0.0,
        "well_conditioned": int(good.sum()),
        "vertices": len(expected),
        "zero_mismatch": int(np.sum(zero != ~np.any(expected != 0, axis=1))),
    }
