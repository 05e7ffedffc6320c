"""The registry of built-in target generators (``@register(name)``) and the ways to build
a target: by name (:func:`create`, :func:`build`) or from a scenario's
:class:`sim.scenario.TargetConfig` (:func:`from_config`: a model or an external mesh)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from .mesh_file import load_mesh
from .target import Part, Target

REGISTRY: dict[str, Callable[..., list[Part] | Target]] = {}
"""Generator of each built-in target name (filled by :func:`register`)."""


def register(name: str):
    """Register a generator ``fn(**params) -> list[Part] | Target`` under ``name``."""
    def deco(fn):
        REGISTRY[name] = fn
        return fn

    return deco


def names() -> list[str]:
    """Names of the built-in targets."""
    return sorted(REGISTRY)


def static_target(name: str, parts: list[Part]) -> Target:
    """A :class:`Target` of ``parts`` that never move, all body."""
    return Target(name, tuple(parts), tuple(True for _ in parts))


def create(name: str, **params) -> Target:
    """Build the built-in target ``name`` as a :class:`Target` (see :func:`names`)."""
    if name not in REGISTRY:
        raise ValueError(f"target.model: unknown target {name!r}; known: {', '.join(names())}")
    out = REGISTRY[name](**params)
    return out if isinstance(out, Target) else static_target(name, out)


def build(name: str, **params) -> list[Part]:
    """Build the built-in target ``name`` as a list of opaque parts in the target frame at
    t = 0 (the static API: no motion; a translucent swept-disc part comes back opaque with
    its :attr:`Part.effective_reflectance`). Articulated rendering uses :func:`create`."""
    if name not in REGISTRY:
        raise ValueError(f"target.model: unknown target {name!r}; known: {', '.join(names())}")
    out = REGISTRY[name](**params)
    if not isinstance(out, Target):
        return out
    return [Part(p.name, p.mesh, p.effective_reflectance) for p in out.flat_parts(0.0)]


def from_config(cfg) -> Target:
    """The :class:`Target` of a :class:`sim.scenario.TargetConfig` (model or mesh).

    Model parameters left None in the config take the generator's documented defaults;
    ``reflectance`` and ``size_m`` apply to plate, sphere and external meshes,
    ``body_reflectance`` to the vehicles (and the building's wall, the trees' foliage),
    ``width_m``, ``height_m``, ``layout_seed`` to the clutter.
    """
    if cfg.mesh is not None:
        parts = load_mesh(cfg.mesh, unit=cfg.mesh_unit, scale=cfg.mesh_scale, reflectance=cfg.reflectance)
        return static_target(Path(cfg.mesh).stem, parts)
    keys = ("body_reflectance", "propeller_reflectance", "propeller_rpm", "propeller_blur", "flap_hz",
            "width_m", "height_m", "layout_seed")
    params = {k: getattr(cfg, k) for k in keys if getattr(cfg, k, None) is not None}
    return create(cfg.model, size_m=cfg.size_m, reflectance=cfg.reflectance, **params)


def check_fraction(name: str, value: float) -> None:
    """Raise a ValueError naming ``target.<name>`` unless ``0 < value <= 1`` (a generator's
    reflectance or fill parameter)."""
    if not 0 < value <= 1:
        raise ValueError(f"target.{name}: must be in (0, 1], got {value!r}")
