"""Validation targets with closed-form returns: a square plate and a sphere."""
from __future__ import annotations

import numpy as np
import trimesh

from .registry import register
from .target import Part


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
