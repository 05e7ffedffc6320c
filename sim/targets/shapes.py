"""Mesh primitives of the built-in targets (trimesh, metres): tubes, cylinders, boxes,
ellipsoids, lofts through cross-sections, flat discs and open rims."""
from __future__ import annotations

import numpy as np
import trimesh

from ..pose import transform

SECTIONS = 64  # circle resolution; a multiple of 4 puts vertices on the +-x and +-y extremes


def tube(p0, p1, radius: float, sections: int = 24) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], float), sections=sections)


def vcyl(radius: float, z0: float, z1: float, x: float = 0.0, y: float = 0.0, sections: int = SECTIONS) -> trimesh.Trimesh:
    """Closed cylinder about a vertical axis at (x, y), z0..z1, vertices at the axis extremes."""
    m = trimesh.creation.cylinder(radius=radius, height=z1 - z0, sections=sections)
    m.apply_translation([x, y, (z0 + z1) / 2])
    return m


def box(extents, center=(0.0, 0.0, 0.0), rotation=None) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=transform(rotation, center))


def ellipsoid(semi_axes, center=(0.0, 0.0, 0.0), count: int = 32) -> trimesh.Trimesh:
    """UV ellipsoid (vertices on the poles and, for count % 4 == 0, on the x and y extremes)."""
    m = trimesh.creation.uv_sphere(radius=1.0, count=[count + 1, count])
    m.apply_scale(np.asarray(semi_axes, float))
    m.apply_translation(center)
    return m


def join(meshes) -> trimesh.Trimesh:
    return trimesh.util.concatenate(list(meshes))


def closed_loft(sections: np.ndarray) -> trimesh.Trimesh:
    """Watertight mesh through closed cross-sections (S, P, 3) (a blade, a wing), capped
    at both ends, outward normals."""
    S, P, _ = sections.shape
    v = sections.reshape(-1, 3)
    faces = []
    for i in range(S - 1):
        for j in range(P):
            a, b = i * P + j, i * P + (j + 1) % P
            c, d = a + P, b + P
            faces += [[a, b, d], [a, d, c]]
    c0, c1 = len(v), len(v) + 1
    v = np.vstack([v, sections[0].mean(axis=0), sections[-1].mean(axis=0)])
    for j in range(P):
        faces.append([c0, (j + 1) % P, j])
        faces.append([c1, (S - 1) * P + j, (S - 1) * P + (j + 1) % P])
    m = trimesh.Trimesh(v, np.array(faces), process=False)
    if m.volume < 0:
        m.invert()
    return m


def disc_caps(radius: float, z0: float, z1: float, sections: int = SECTIONS) -> trimesh.Trimesh:
    """Two flat discs of ``radius`` at z0 (normal -z) and z1 (normal +z)."""
    ang = 2 * np.pi * np.arange(sections) / sections
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    v = np.vstack([np.c_[ring, np.full(sections, z0)], [[0, 0, z0]], np.c_[ring, np.full(sections, z1)], [[0, 0, z1]]])
    c0, c1 = sections, 2 * sections + 1
    f = []
    for j in range(sections):
        k = (j + 1) % sections
        f.append([c0, k, j])  # bottom, facing -z
        f.append([c1, sections + 1 + j, sections + 1 + k])  # top, facing +z
    return trimesh.Trimesh(v, np.array(f), process=False)


def rim(radius: float, z0: float, z1: float, sections: int = SECTIONS) -> trimesh.Trimesh:
    """Open cylinder wall of ``radius`` from z0 to z1, outward normals."""
    ang = 2 * np.pi * np.arange(sections) / sections
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    v = np.vstack([np.c_[ring, np.full(sections, z0)], np.c_[ring, np.full(sections, z1)]])
    f = []
    for j in range(sections):
        k = (j + 1) % sections
        f += [[j, k, sections + k], [j, sections + k, sections + j]]
    return trimesh.Trimesh(v, np.array(f), process=False)
