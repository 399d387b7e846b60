"""Pillow's scalable default font (FreeType, Pillow >= 10.1), with measurements cached."""

from __future__ import annotations

from functools import lru_cache

from PIL import ImageFont


@lru_cache(maxsize=64)
def font(size: int) -> ImageFont.FreeTypeFont:
    """Pillow's default FreeType font at ``size`` pixels; RuntimeError without FreeType."""
    f = ImageFont.load_default(size=size)
    if not isinstance(f, ImageFont.FreeTypeFont):  # pragma: no cover - Pillow built without FreeType
        raise RuntimeError("the virtual phone needs Pillow >= 10.1 built with FreeType")
    return f


@lru_cache(maxsize=16384)
def text_width(s: str, size: int) -> int:
    """The width of ``s`` in pixels at font ``size``."""
    return int(round(font(size).getlength(s)))


@lru_cache(maxsize=64)
def line_height(size: int) -> int:
    """A line's height (ascent plus descent) at font ``size``."""
    ascent, descent = font(size).getmetrics()
    return ascent + descent
