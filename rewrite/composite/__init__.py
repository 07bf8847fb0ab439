"""Stage 6, compositing: the planned mouth images stitched into background frames, written as mp4.

:func:`render` is the stage's entry point (see ``docs/compositing.md``); the submodules are the
pure pieces it is made of: :mod:`~rewrite.composite.background` (which frames),
:mod:`~rewrite.composite.warp` (geometry), :mod:`~rewrite.composite.mask` (where),
:mod:`~rewrite.composite.color` (illumination), :mod:`~rewrite.composite.blend` (one frame) and
:mod:`~rewrite.composite.debug` (pictures for people).
"""

from rewrite.composite.debug import KINDS as DEBUG_KINDS
from rewrite.composite.render import footage_fps, render

__all__ = ["DEBUG_KINDS", "footage_fps", "render"]
