"""The figure registry: each figure module registers its drawing function with
:func:`figure`; :func:`benchmarks.figures.draw_all` draws them in this order."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from ..claims import profile_variants

@dataclass(frozen=True)
class Figure:
    """A registered figure: file stem ``name``, ``caption``, the ``scenes`` it can be drawn
    from (first present wins), the ``trackers`` whose results it reads, the function and
    the keyword ``options`` it is called with."""

    name: str
    caption: str
    scenes: tuple[str, ...]  # the paper scenes, then their profile variants (claims.profile_variants)
    draw: Callable
    trackers: tuple[str, ...] = ()
    options: dict = field(default_factory=dict)


FIGURES: dict[str, Figure] = {}
"""Registered figures by name, in drawing order."""


def figure(name: str, *, caption: str, scenes, trackers=(), **options):
    """Decorator: register ``fn`` as figure ``name`` (may be stacked to register one
    function several times with other ``options``). ``scenes``: the paper scenes it is
    drawn from; their paper-profile variants (:func:`benchmarks.claims.profile_variants`)
    are added after them."""
    scenes = (scenes,) if isinstance(scenes, str) else tuple(scenes)
    scenes = scenes + tuple(v for s in scenes for v in profile_variants(s))

    def deco(fn):
        if name in FIGURES and FIGURES[name].draw is not fn:
            raise ValueError(f"figure {name!r} is already registered")
        FIGURES[name] = Figure(name, caption, scenes, fn, tuple(trackers), dict(options))
        return fn

    return deco


def names() -> list[str]:
    """Registered figure names, in drawing order."""
    return list(FIGURES)
