"""External mesh files (STL, OBJ, PLY via trimesh) as a target part in metres."""
from __future__ import annotations

from pathlib import Path

import trimesh

from .target import Part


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
