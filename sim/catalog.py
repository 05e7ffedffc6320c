"""Where scenarios and suites live: ``scenes/*.toml`` (by name or path) and
``scenes/suites/*.toml``."""
from __future__ import annotations

import os
import tomllib
from pathlib import Path

from .scenario import Scenario, ScenarioError, load_scenario

SCENES_DIR = Path(os.environ.get("GMAPD_SCENES", Path(__file__).resolve().parent.parent / "scenes"))


def scene_path(name_or_path: str | Path) -> Path:
    """A scenario file given as a path, or as a name under ``scenes/`` (with or without
    ``.toml``, subfolders allowed: ``validation/plate_100m``)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    for cand in (SCENES_DIR / p, SCENES_DIR / f"{p}.toml"):
        if cand.is_file():
            return cand
    raise ScenarioError(f"{name_or_path}: no such scenario file or scene name (see `gmapd scenes`)")


def load(name_or_path: str | Path, **overrides) -> Scenario:
    return load_scenario(scene_path(name_or_path), **overrides)


def scene_names() -> list[str]:
    """Scene names relative to ``scenes/`` without ``.toml`` (suites excluded)."""
    out = []
    for p in sorted(SCENES_DIR.rglob("*.toml")):
        rel = p.relative_to(SCENES_DIR)
        if rel.parts[0] == "suites" or rel.parts[0].startswith("dataset"):
            continue
        out.append(str(rel.with_suffix("")))
    return out


def suite_names() -> list[str]:
    return sorted(p.stem for p in (SCENES_DIR / "suites").glob("*.toml"))


def load_suite(name: str) -> dict:
    """A suite: ``{"name", "description", "entries": [{"scene", "frames", "seeds"}],
    "tracker_modules"}``.

    A suite file holds ``[[sequence]]`` tables with ``scene`` (name), optional ``frames``
    (override) and ``seeds`` (list of ints, default [0]), and optionally a top-level
    ``tracker_module = ["package.module:Class", ...]``: outside GOT-10k trackers that
    ``gmapd bench`` runs on the suite as well (as ``--tracker-module``).
    """
    path = SCENES_DIR / "suites" / f"{name}.toml"
    if not path.is_file():
        raise ScenarioError(f"suite: unknown suite {name!r}; known: {', '.join(suite_names())}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    entries = []
    for k, e in enumerate(data.get("sequence", [])):
        if "scene" not in e:
            raise ScenarioError(f"{path}: sequence[{k}].scene: required field is missing")
        unknown = set(e) - {"scene", "frames", "seeds"}
        if unknown:
            raise ScenarioError(f"{path}: sequence[{k}].{sorted(unknown)[0]}: unknown key")
        seeds = e.get("seeds", [0])
        if not isinstance(seeds, list) or not all(isinstance(s, int) and s >= 0 for s in seeds):
            raise ScenarioError(f"{path}: sequence[{k}].seeds: must be a list of non-negative ints, got {seeds!r}")
        frames = e.get("frames")
        if frames is not None and (not isinstance(frames, int) or frames < 1):
            raise ScenarioError(f"{path}: sequence[{k}].frames: must be an int >= 1, got {frames!r}")
        scene_path(e["scene"])
        entries.append({"scene": e["scene"], "frames": frames, "seeds": seeds})
    if not entries:
        raise ScenarioError(f"{path}: sequence: a suite needs at least one [[sequence]]")
    mods = data.get("tracker_module", [])
    if not isinstance(mods, list) or not all(isinstance(m, str) and ":" in m for m in mods):
        raise ScenarioError(f"{path}: tracker_module: must be a list of 'package.module:Class' strings, got {mods!r}")
    return {"name": name, "description": data.get("description", ""), "entries": entries,
            "tracker_modules": list(mods)}
