"""Which overlay layers the video views draw: one shared, GUI-free switch board per session.

The legend's checkboxes, the View menu and scripts write it; every video view,
the annotation controller and the legend redraw on :attr:`Layers.changed`.
GUI-free: psygnal only, no Qt.
"""

from __future__ import annotations

import weakref

from psygnal import Signal

__all__ = ["LAYERS", "LAYER_TITLES", "LAYER_HELP", "Layers", "layers_for"]

#: layer names, in legend order
LAYERS = ("keypoints", "skeleton", "markers", "boxes", "ids", "predictions", "clicks", "reprojections")

#: what the legend says for each layer (short: the legend dock stays narrow)
LAYER_TITLES = {
    "keypoints": "Keypoints", "skeleton": "Skeleton", "markers": "Mo-cap markers", "boxes": "Boxes",
    "ids": "Bird IDs", "predictions": "Detector predictions", "clicks": "Clicks", "reprojections": "Reprojections",
}

#: the legend's tooltip for each layer
LAYER_HELP = {
    "keypoints": "Keypoints from mo-cap: filled in the keypoint's colour, ringed in the bird's colour",
    "skeleton": "Skeleton edges of the species plan, in the bird's colour (thicker: the selected bird)",
    "markers": "Mo-cap markers: small grey squares ringed in the bird's colour",
    "boxes": "Bounding boxes, in the bird's colour",
    "ids": "Bird names, placed clear of other names and of box lines",
    "predictions": "Detector predictions (x), in the keypoint's colour",
    "clicks": "Your clicks (+), in the keypoint's colour; the white ring is the current keypoint",
    "reprojections": "Reprojection of the triangulated clicks (ring) and the residual line to each click",
}


class Layers:
    """Visibility of each overlay layer (all shown at first).

    Parameters
    ----------
    names : tuple of str
        The layers (default :data:`LAYERS`).

    Notes
    -----
    ``changed(str, bool)`` is emitted with the layer and its new visibility, only on a real change.
    """

    changed = Signal(str, bool)

    def __init__(self, names=LAYERS) -> None:
        self._on = {str(n): True for n in names}

    @property
    def names(self) -> tuple[str, ...]:
        """The layers, in legend order."""
        return tuple(self._on)

    def visible(self, name: str) -> bool:
        """Whether layer ``name`` is drawn."""
        return self._on[self._check(name)]

    def set_visible(self, name: str, on: bool) -> None:
        """Show or hide layer ``name``."""
        on = bool(on)
        if self._on[self._check(name)] != on:
            self._on[name] = on
            self.changed.emit(name, on)

    def toggle(self, name: str) -> bool:
        """Flip layer ``name``; returns its new visibility."""
        self.set_visible(name, not self.visible(name))
        return self._on[name]

    def as_dict(self) -> dict[str, bool]:
        """{layer: visible} (a copy)."""
        return dict(self._on)

    def _check(self, name: str) -> str:
        if name not in self._on:
            raise KeyError(f"unknown overlay layer {name!r}; one of {self.names}")
        return name


_SHARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def layers_for(owner) -> Layers:
    """The one :class:`Layers` of ``owner`` (a Session): created on first use, shared by every view of it."""
    layers = _SHARED.get(owner)
    if layers is None:
        layers = _SHARED[owner] = Layers()
    return layers
