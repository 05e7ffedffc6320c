"""Mesh files: an external mesh (STL, OBJ, PLY via trimesh) read as a target part in
metres, and a built-in target written out as a reviewable Wavefront OBJ text file (one
``o`` object per part, as ``meshes/elf4.obj``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from .target import Part, Target

OBJ_DECIMALS = 10
"""Decimals of the vertex coordinates [m] that :func:`write_obj` writes (0.1 nm)."""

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


def write_obj(target: Target, path: str | Path, *, t_s: float = 0.0) -> Path:
    """Write ``target``'s parts at ``t_s`` [s], in the target frame, to the Wavefront OBJ
    text file ``path``: a header comment, then per part a ``# part`` comment (name,
    reflectance, opacity, body), ``o <name>``, its vertices [m] (``OBJ_DECIMALS``
    decimals) and its triangles (1-based, numbered across the file). The same target gives
    the same bytes. Returns ``path``."""
    path = Path(path)
    lines = [f"# {target.name}: built-in target of gmapd-bench (sim.targets), target frame (x right, y nose, z up) [m]",
             f"# at t = {t_s:g} s, {len(target.parts)} parts; regenerate: sim.targets.write_obj(sim.targets.create"
             f"({target.name!r}), path)"]
    base = 1
    for part, body in zip(target.flat_parts(t_s), target.body):
        v = np.asarray(part.mesh.vertices, np.float64)
        f = np.asarray(part.mesh.faces, np.int64) + base
        lines.append(f"# part {part.name} reflectance {part.reflectance:.6g} opacity {part.opacity:.6g} "
                     f"body {str(bool(body)).lower()}")
        lines.append(f"o {part.name}")
        lines += [f"v {x:.{OBJ_DECIMALS}f} {y:.{OBJ_DECIMALS}f} {z:.{OBJ_DECIMALS}f}" for x, y, z in v]
        lines += [f"f {a} {b} {c}" for a, b, c in f]
        base += len(v)
    path.write_text("\n".join(lines) + "\n")
    return path
