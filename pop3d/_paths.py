"""Where pop3d finds the files it ships (species files, icons)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["resource_path"]

_PKG = Path(__file__).resolve().parent


def resource_path(*parts: str) -> Path:
    """Path of a shipped resource, in a source checkout or an installed wheel.

    Parameters
    ----------
    *parts : str
        Path below ``resources/``, e.g. ``("species", "pigeon.toml")``.
    """
    for base in (_PKG / "_resources", _PKG.parent / "resources"):
        candidate = base.joinpath(*parts)
        if candidate.exists():
            return candidate
    raise FileNotFoundError(f"pop3d resource not found: resources/{'/'.join(parts)}")
