"""Mitsuba / Dr.Jit backend selection.

Dr.Jit's LLVM backend needs libLLVM >= 16 (Dr.Jit 1.x fails on LLVM 15 with
"Cannot select ... fminimum"). :func:`ensure_llvm` finds one and sets
``DRJIT_LIBLLVM_PATH`` *before* drjit is imported; :func:`set_variant` imports Mitsuba
and mitransient in the requested variant (``llvm_ad_mono`` by default, ``cuda_ad_mono``
when asked for and a CUDA device is present).
"""
from __future__ import annotations

import glob
import os
import re

DEFAULT_VARIANT = "llvm_ad_mono"
SUPPORTED_VARIANTS = ("llvm_ad_mono", "cuda_ad_mono", "scalar_mono")
MIN_LLVM_MAJOR = 16

_SEARCH_GLOBS = (
    "/usr/lib/*/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
)


class BackendError(RuntimeError):
    """No usable Mitsuba backend (missing libLLVM >= 16 or CUDA device)."""


def _llvm_major(path: str) -> int | None:
    m = re.search(r"libLLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path))
    if m:
        return int(m.group(1))
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def find_libllvm() -> str | None:
    """Path of the newest libLLVM shared library with major version >= 16, or None."""
    candidates: list[tuple[int, str]] = []
    for pattern in _SEARCH_GLOBS:
        for path in glob.glob(pattern):
            major = _llvm_major(path)
            if major is not None and major >= MIN_LLVM_MAJOR and os.path.isfile(path):
                candidates.append((major, path))
    if not candidates:
        return None
    candidates.sort(key=lambda c: (c[0], -len(c[1])))
    return candidates[-1][1]


def ensure_llvm() -> str:
    """Set ``DRJIT_LIBLLVM_PATH`` to a libLLVM >= 16 unless already set; return it.

    Raises
    ------
    BackendError
        When no libLLVM >= 16 exists (install Debian's ``libllvm19``).
    """
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current and os.path.isfile(current):
        return current
    path = find_libllvm()
    if path is None:
        raise BackendError(
            "no libLLVM >= 16 found for Dr.Jit's LLVM backend (LLVM 14/15 do not work); "
            "install it with `apt-get install libllvm19` or set DRJIT_LIBLLVM_PATH"
        )
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


_active: str | None = None


def set_variant(variant: str | None = None):
    """Import Mitsuba (and register mitransient's plugins) in ``variant``; return ``mi``.

    Parameters
    ----------
    variant : str, optional
        ``"llvm_ad_mono"`` (default, from ``GMAPD_VARIANT`` when set) or
        ``"cuda_ad_mono"``. Only monochromatic variants are allowed: the simulator works
        at the single laser wavelength (docs/physics.md#transient-rendering).
    """
    global _active
    variant = variant or os.environ.get("GMAPD_VARIANT") or DEFAULT_VARIANT
    if variant not in SUPPORTED_VARIANTS:
        raise BackendError(
            f"variant: must be one of {', '.join(SUPPORTED_VARIANTS)}, got {variant!r}"
        )
    if variant.startswith("llvm"):
        ensure_llvm()
    import mitsuba as mi

    if _active != variant:
        try:
            mi.set_variant(variant)
        except (ImportError, AttributeError) as exc:  # variant absent or no device
            raise BackendError(f"variant: {variant} is not available here ({exc})") from exc
        import mitransient  # noqa: F401  (registers transient plugins for the variant)

        _active = variant
    return mi


def active_variant() -> str | None:
    """The variant set by :func:`set_variant`, or None before the first call."""
    return _active
