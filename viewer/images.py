"""Screenshots for the browser: which blobs are images, and small thumbnails of them."""

from __future__ import annotations

import io

from PIL import Image

_MAGIC = ((b"\x89PNG\r\n\x1a\n", "image/png"), (b"\xff\xd8\xff", "image/jpeg"), (b"GIF8", "image/gif"))
THUMB_BOX = (120, 240)


def image_type(data: bytes) -> str | None:
    """The MIME type of an image blob; None for anything else (UI dumps, environment snapshots)."""
    for magic, mime in _MAGIC:
        if data.startswith(magic):
            return mime
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    return None


def thumbnail(data: bytes) -> bytes:
    """A small JPEG of a screenshot, for the tree's node cards."""
    with Image.open(io.BytesIO(data)) as im:
        small = im.convert("RGB")
        small.thumbnail(THUMB_BOX)
        buf = io.BytesIO()
        small.save(buf, format="JPEG", quality=80)
        return buf.getvalue()


__all__ = ["THUMB_BOX", "image_type", "thumbnail"]
