"""Implicit surfaces: the OpenCL C source of a user's f(p) and its gradient,
and the built-in surfaces (docs/algorithms.md).

An expression is OpenCL C of type float in ``p`` (a float3) and the names
of its parameters (floats or float3s), e.g. ``"dot(p, p) - 1.0f"`` or
``"dot(p - center, p - center) - radius * radius"`` with
``params={"center": (0, 0, 0), "radius": 2.0}``.
"""

from __future__ import annotations

import re
from typing import NamedTuple

import numpy as np

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_RESERVED = {"p", "step", "params"}

BUILTINS = {
    "sphere": (
        "dot(p - center, p - center) - radius * radius",
        {"center": (0.0, 0.0, 0.0), "radius": 1.0},
    ),
    "ellipsoid": (
        "dot((p - center) / radii, (p - center) / radii) - 1.0f",
        {"center": (0.0, 0.0, 0.0), "radii": (1.0, 1.0, 1.0)},
    ),
    "plane": ("dot(p - point, normal)", {"point": (0.0, 0.0, 0.0), "normal": (0.0, 0.0, 1.0)}),
    "cylinder": (
        "dot((p - point) - dot(p - point, axis) * axis, (p - point) - dot(p - point, axis) * axis) - radius * radius",
        {"point": (0.0, 0.0, 0.0), "axis": (0.0, 0.0, 1.0), "radius": 1.0},
    ),
    "torus": (
        "(length((p - center) - dot(p - center, axis) * axis) - major) * "
        "(length((p - center) - dot(p - center, axis) * axis) - major) + "
        "dot(p - center, axis) * dot(p - center, axis) - minor * minor",
        {"center": (0.0, 0.0, 0.0), "axis": (0.0, 0.0, 1.0), "major": 1.0, "minor": 0.25},
    ),
}
"""name -> (f, default parameters).  ``axis`` and ``normal`` are normalized
by the host; the ellipsoid is axis-aligned; the torus's ``major`` radius is
from its center to its tube's center, ``minor`` the tube's radius."""

_UNIT_PARAMETERS = {"axis", "normal"}


class Surface(NamedTuple):
    """A resolved implicit surface: what the backends evaluate."""

    f: str
    """OpenCL C expression of type float in ``p`` and the parameters."""
    grad: str | None
    """OpenCL C expression of type float3, or None (central differences)."""
    params: dict[str, np.ndarray]
    """name -> float64 array of shape () or (3,) (unit for axis/normal)."""
    builtin: str | None
    """The built-in's name (a key of BUILTINS), or None for a user's f."""


class ImplicitExpressionError(ValueError):
    """A user's implicit expression does not compile; the message holds the
    expression and the compiler log."""


def resolve(f: str, grad: str | None, params: dict | None) -> tuple[str, str | None, dict[str, np.ndarray]]:
    """(f expression, gradient expression or None, parameters as float64
    arrays of shape () or (3,)), with a built-in's defaults filled in."""
    if not isinstance(f, str) or not f.strip():
        raise TypeError(f"f must be a non-empty OpenCL C expression or one of {tuple(BUILTINS)}; found {f!r}")
    if grad is not None and (not isinstance(grad, str) or not grad.strip()):
        raise TypeError(f"grad must be None or a non-empty OpenCL C expression of type float3; found {grad!r}")
    given = dict(params or {})
    if f in BUILTINS:
        f, defaults = BUILTINS[f]
        unknown = set(given) - set(defaults)
        if unknown:
            raise ValueError(f"unknown parameters {sorted(unknown)} for this built-in; it takes {sorted(defaults)}")
        given = {**defaults, **given}
    resolved = {}
    for name, value in given.items():
        if not isinstance(name, str) or not _IDENTIFIER.match(name) or name in _RESERVED or name.startswith("cln_"):
            raise ValueError(f"parameter name {name!r} must be a C identifier, not p, step, params or cln_*")
        array = np.asarray(value, np.float64)
        if array.shape not in ((), (3,)) or not np.isfinite(array).all():
            raise ValueError(f"parameter {name!r} must be a finite number or 3-vector; found {value!r}")
        if name in _UNIT_PARAMETERS and array.shape == (3,):
            length = np.linalg.norm(array)
            if length == 0:
                raise ValueError(f"parameter {name!r} must not be the zero vector")
            array = array / length
        resolved[name] = array
    return f, grad, resolved


def surface(f: str, grad: str | None, params: dict | None) -> Surface:
    """``resolve`` as a Surface that remembers which built-in it is."""
    builtin = f if isinstance(f, str) and f in BUILTINS else None
    return Surface(*resolve(f, grad, params), builtin)


def source(f: str, grad: str | None, params: dict[str, np.ndarray]) -> tuple[str, np.ndarray]:
    """The generated OpenCL C (placed before kernels/implicit_normals.cl) and
    the packed float32 parameter values it reads."""
    declarations, values = [], []
    for name, value in params.items():
        k = len(values)
        if value.shape == ():
            declarations.append(f"    const float {name} = cln_params[{k}];")
            values.append(float(value))
        else:
            declarations.append(
                f"    const float3 {name} = (float3)(cln_params[{k}], cln_params[{k + 1}], cln_params[{k + 2}]);"
            )
            values.extend(float(x) for x in value)
    body = "\n".join(declarations)
    lines = [
        "CLN_INLINE float cln_implicit_f(float3 p, __constant float *cln_params)",
        "{",
        body,
        "    (void)cln_params;",
        f"    return (float)({f});",
        "}",
        "CLN_INLINE float3 cln_implicit_grad(float3 p, __constant float *cln_params, float step)",
        "{",
    ]
    if grad is None:  # central differences
        lines += [
            "    float3 dx = (float3)(step, 0.0f, 0.0f), dy = (float3)(0.0f, step, 0.0f);",
            "    float3 dz = (float3)(0.0f, 0.0f, step);",
            "    return (float3)(cln_implicit_f(p + dx, cln_params) - cln_implicit_f(p - dx, cln_params),",
            "                    cln_implicit_f(p + dy, cln_params) - cln_implicit_f(p - dy, cln_params),",
            "                    cln_implicit_f(p + dz, cln_params) - cln_implicit_f(p - dz, cln_params));",
        ]
    else:
        lines += [body, "    (void)cln_params;", "    (void)step;", f"    return (float3)({grad});"]
    lines.append("}")
    packed = np.asarray(values if values else [0.0], np.float32)
    return "\n".join(lines), packed
