"""Compositing: the object and its floor shadow into the real frame (differential rendering)."""

from probelit.composite.differential import Compositor, pixel_rays

__all__ = ["Compositor", "pixel_rays"]
