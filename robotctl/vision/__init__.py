"""Colour landmarks in camera frames: :class:`ColourClassifier` (cameras live in ``cameras.py``)."""

from robotctl.vision.lut import ColourClassifier

__all__ = ["ColourClassifier"]
