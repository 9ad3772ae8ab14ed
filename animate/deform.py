"""Compatibility name: ``animate.deform.Deformer`` (see :mod:`animate`)."""

from autofdp.animate.deform import Deformer

__all__ = ["Deformer"]
