"""Static clutter for scenes with several objects: a building facade with windows and a
line of trees."""
from __future__ import annotations

import numpy as np
import trimesh

from .registry import check_fraction, register
from .shapes import box, ellipsoid, join, vcyl
from .target import Part, Target


@register("building")
def building(*, width_m: float = 40.0, height_m: float = 60.0, body_reflectance: float = 0.30,
             glass_reflectance: float = 0.05, floor_m: float = 3.5, bay_m: float = 3.0,
             window_m: tuple[float, float] = (1.5, 1.8), sill_m: float = 0.9, depth_m: float = 0.5, **_) -> Target:
    """Building facade: a wall ``width_m`` x ``height_m`` with a grid of windows.

    The wall is a box in the local x-z plane (x across, z up) whose front face lies at
    y = 0 facing -y (a sensor looking along +y sees it head-on, like :func:`plate`),
    ``depth_m`` thick behind it. The origin is the foot of the facade's centre: a
    ``position_m`` with z = 0 stands it on the ground. Windows: one per bay of ``bay_m``
    (3 m) on every floor of ``floor_m`` (3.5 m), ``window_m`` = (1.5, 1.8) m wide x tall,
    sill ``sill_m`` above the floor, centred in the bay; each a flat pane 2 cm proud of
    the wall (a recessed window would need holes in the wall; the 2 cm shift is below the
    7.5 cm TDC bin). Parts: ``wall``, ``glass`` (both body: static).

    Reflectances at 1064 nm (assumptions): weathered grey concrete 0.30 (``body_reflectance``;
    construction-concrete spectra of the ASTER/ECOSTRESS spectral library lie near 0.3-0.4
    around 1 um); glass 0.05 (``glass_reflectance``): float glass reflects ~4 % per surface
    specularly (Fresnel, n = 1.5) and returns almost nothing diffusely to an off-normal
    sensor, so a window's return is the dim room behind it, a dark Lambertian stand-in.
    A few hundred faces.
    """
    for n, v in (("body_reflectance", body_reflectance), ("glass_reflectance", glass_reflectance)):
        check_fraction(n, v)
    ww, wh = (float(x) for x in window_m)
    if not (width_m > 0 and height_m > 0 and depth_m > 0 and floor_m > 0 and bay_m > 0):
        raise ValueError(f"target: building needs width_m, height_m > 0, got {width_m!r}, {height_m!r}")
    if not (0 < ww < bay_m and 0 < wh and sill_m >= 0 and sill_m + wh < floor_m):
        raise ValueError(f"target: building windows {window_m!r} with sill {sill_m!r} do not fit a "
                         f"{bay_m!r} m bay of a {floor_m!r} m floor")
    wall = box((width_m, depth_m, height_m), (0.0, depth_m / 2, height_m / 2))
    n_bays, n_floors = int(width_m // bay_m), int(height_m // floor_m)
    x0 = -n_bays * bay_m / 2
    v, f = [], []
    for i in range(n_bays):
        xc = x0 + (i + 0.5) * bay_m
        for j in range(n_floors):
            z = j * floor_m + sill_m
            k = len(v)
            v += [[xc - ww / 2, -0.02, z], [xc + ww / 2, -0.02, z], [xc + ww / 2, -0.02, z + wh], [xc - ww / 2, -0.02, z + wh]]
            f += [[k, k + 1, k + 2], [k, k + 2, k + 3]]  # normals towards -y
    parts = [Part("wall", wall, body_reflectance)]
    if f:
        parts.append(Part("glass", trimesh.Trimesh(np.array(v, float), np.array(f), process=False), glass_reflectance))
    info = {"width_m": width_m, "height_m": height_m, "windows": len(f) // 2, "bay_m": bay_m, "floor_m": floor_m}
    return Target("building", tuple(parts), tuple(True for _ in parts), None, None, info)


@register("tree-line")
def tree_line(*, width_m: float = 40.0, height_m: float = 10.0, layout_seed: int = 0, body_reflectance: float = 0.45,
              trunk_reflectance: float = 0.30, spacing_m: float = 5.0, **_) -> Target:
    """A line of deciduous trees along the local x axis, ``width_m`` long, feet at z = 0.

    One tree per ``spacing_m`` (5 m), at seeded positions (+-20 % of the spacing along
    the line, +-1.5 m across it) and heights (``height_m`` x U(0.8, 1.2)); for a tree of
    height h: trunk a cylinder of radius 0.1 + 0.015 h from the ground to 0.5 h, crown an
    ellipsoid from 0.35 h to h (semi-axes 0.22 h x U(0.85, 1.15) across, 0.325 h up).
    Parts ``trunks``, ``crowns`` (both body: static); ~300 faces per tree. Sizes and
    positions come from ``numpy.random.default_rng([layout_seed, STREAM])``.

    Reflectances at 1064 nm (assumptions): foliage 0.45 (``body_reflectance``): green
    leaves sit on the near-infrared plateau, 0.4-0.5 from 750 to 1300 nm (PROSPECT-class
    leaf spectra); a solid crown ignores the gaps and self-shadowing that make a real
    canopy's return lower and spread in range. Bark 0.30.
    """
    for n, v in (("body_reflectance", body_reflectance), ("trunk_reflectance", trunk_reflectance)):
        check_fraction(n, v)
    if not (width_m > 0 and height_m > 0 and spacing_m > 0):
        raise ValueError(f"target: tree-line needs width_m, height_m > 0, got {width_m!r}, {height_m!r}")
    rng = np.random.default_rng([int(layout_seed), 0x54524545])  # "TREE"
    n = max(1, int(round(width_m / spacing_m)))
    xs = -width_m / 2 + (np.arange(n) + 0.5) * (width_m / n) + rng.uniform(-0.2, 0.2, n) * spacing_m
    ys = rng.uniform(-1.5, 1.5, n)
    hs = height_m * rng.uniform(0.8, 1.2, n)
    rs = rng.uniform(0.85, 1.15, n)
    trunks, crowns = [], []
    for x, y, h, r in zip(xs, ys, hs, rs):
        trunks.append(vcyl(0.1 + 0.015 * h, 0.0, 0.5 * h, x, y, sections=12))
        crowns.append(ellipsoid((0.22 * h * r, 0.22 * h * r, 0.325 * h), (x, y, 0.675 * h), count=12))
    parts = (Part("trunks", join(trunks), trunk_reflectance), Part("crowns", join(crowns), body_reflectance))
    info = {"trees": n, "x_m": xs.tolist(), "y_m": ys.tolist(), "height_m": hs.tolist(), "layout_seed": int(layout_seed)}
    return Target("tree-line", parts, (True, True), None, None, info)
