"""Compatibility name: ``animate.Deformer`` for scripts written against the old layout.

The evaluation tools in ``../shared/tools`` import ``animate.deform.Deformer`` or
``animate.Deformer``; the animation code itself is :mod:`autofdp.animate`.
"""

from autofdp.animate.deform import Deformer

__all__ = ["Deformer"]
