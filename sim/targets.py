"""Target geometry: built-in targets and external meshes, as trimesh meshes in metres.

Each built-in target is a function registered under a name; ``names()`` lists them.
A target is a list of :class:`Part` (mesh + material name + reflectance), so bodies and
propellers can carry different 1064 nm reflectances. Local frame: x right, y forward
(away from the sensor for a side view), z up; the origin is the target's reference
centre.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh


@dataclass(frozen=True)
class Part:
    """One rigid piece of a target: mesh in metres (local frame), material, reflectance."""

    name: str
    mesh: trimesh.Trimesh
    reflectance: float


_REGISTRY: dict[str, Callable[..., list[Part]]] = {}


def register(name: str):
    def deco(fn):
        _REGISTRY[name] = fn
        return fn

    return deco


def names() -> list[str]:
    """Names of the built-in targets."""
    return sorted(_REGISTRY)


def build(name: str, **params) -> list[Part]:
    """Build the built-in target ``name`` (see :func:`names`)."""
    if name not in _REGISTRY:
        raise ValueError(f"target.model: unknown target {name!r}; known: {', '.join(names())}")
    return _REGISTRY[name](**params)


@register("plate")
def plate(*, size_m: float = 1.0, reflectance: float = 0.3, **_) -> list[Part]:
    """Square plate of side ``size_m`` in the local x-z plane, normal along -y (facing
    a sensor that looks along +y). Tilt it with the target's orientation."""
    h = size_m / 2
    v = np.array([[-h, 0, -h], [h, 0, -h], [h, 0, h], [-h, 0, h]], float)
    f = np.array([[0, 2, 1], [0, 3, 2]])  # normals towards -y
    return [Part("plate", trimesh.Trimesh(v, f, process=False), reflectance)]


@register("sphere")
def sphere(*, size_m: float = 1.0, reflectance: float = 0.3, **_) -> list[Part]:
    """Sphere of diameter ``size_m`` (icosphere, 5 subdivisions: ~10k faces)."""
    m = trimesh.creation.icosphere(subdivisions=5, radius=size_m / 2)
    return [Part("sphere", m, reflectance)]


_UNIT_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def load_mesh(path: str | Path, *, unit: str = "m", scale: float = 1.0, reflectance: float = 0.3,
              center: bool = True) -> list[Part]:
    """Load an external mesh (STL, OBJ, PLY via trimesh) as one part, converted to metres.

    ``center`` moves the bounding-box centre to the origin.
    """
    path = Path(path)
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types on bad files
        raise ValueError(f"target.mesh: cannot read {path}: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"target.mesh: {path} holds no triangles")
    if unit not in _UNIT_TO_M:
        raise ValueError(f"target.mesh_unit: must be one of {', '.join(_UNIT_TO_M)}, got {unit!r}")
    m = loaded.copy()
    m.apply_scale(_UNIT_TO_M[unit] * scale)
    if center:
        m.apply_translation(-m.bounds.mean(axis=0))
    return [Part(path.stem, m, reflectance)]
