"""Target geometry: built-in targets and external meshes, as trimesh meshes in metres.

A target is a fixed list of rigid :class:`Part` (mesh + name + 1064 nm reflectance) and,
for articulated targets, a motion: ``Target.transforms(t)`` gives each part's 4x4
part-to-target transform at time ``t`` (spinning propellers, flapping wings). The number
of parts and every mesh's topology never change, so a renderer builds its scene once and
only moves vertices (``Target.placed(t, pose)`` gives ``(Part, 4x4 part-to-world)``).

Frames (see :mod:`sim.pose`): target (body) frame x right (starboard), y forward (nose),
z up, origin at the target's reference centre: for the vehicles the centre of the body's
side-view box. The *side view* looks along the body x axis (from the right): its image
width W runs along y (nose to tail) and its height H along z. With the default sensor
(looking north, +y) a vehicle is seen from the side when its nose points east or west
(yaw -90 or +90 deg).

Registered generators (``names()``): ``plate``, ``sphere`` (validation), ``elf4`` (DJI
Phantom 4 class quadcopter, the paper's target), ``fixed-wing``, ``bird``, ``balloon``, and
static clutter for scenes with several objects: ``building`` (a facade with windows),
``tree-line`` (trunks and crowns).
``create(name)`` gives a :class:`Target`; ``build(name)`` the flat list of parts at t = 0
(the original API); ``from_config(TargetConfig)`` does either, or loads an external mesh.

Reflectances are Lambertian albedos at 1064 nm; the values below are assumptions (no
1064 nm measurement of these materials is published that we know of), documented where
they are set.
Modules: :mod:`~sim.targets.target` (:class:`Part`, :class:`Target`),
:mod:`~sim.targets.registry` (``register``, ``names``, ``create``, ``build``,
``from_config``), :mod:`~sim.targets.shapes` (mesh primitives),
:mod:`~sim.targets.propellers` (blades and their swept disc),
:mod:`~sim.targets.validation` (plate, sphere), :mod:`~sim.targets.vehicles` (elf4,
fixed-wing, bird, balloon), :mod:`~sim.targets.clutter` (building, tree-line),
:mod:`~sim.targets.mesh_file` (reading external meshes, writing a target as OBJ).
"""
from __future__ import annotations

from . import clutter, validation, vehicles  # noqa: F401  (register the generators)
from .clutter import building, tree_line
from .mesh_file import load_mesh, write_obj
from .registry import build, create, from_config, names, register
from .target import Part, Target, side_extent_m
from .validation import plate, sphere
from .vehicles import (ELF4_BODY_SIDE_M, ELF4_DEPLOYED_SIDE_M, balloon, bird, blade_angles_deg, elf4, fixed_wing,
                       flap_angle_deg)

__all__ = ["Part", "Target", "register", "names", "build", "create", "from_config", "load_mesh", "write_obj",
           "side_extent_m", "plate", "sphere", "elf4", "fixed_wing", "bird", "balloon", "building", "tree_line",
           "blade_angles_deg", "flap_angle_deg", "ELF4_BODY_SIDE_M", "ELF4_DEPLOYED_SIDE_M"]
