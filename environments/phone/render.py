"""Paint a layout's draw operations with Pillow, fast enough for search.

Three caches keep a 1080x2400 frame cheap: encoded screens by their draw operations (two
states that look alike share one image; shared by every phone of the process, so that a
pool's devices, or the phones of one search after another, paint a screen once), text masks
by (text, size), and static groups (the keyboard) as ready tiles.  The observation's screenshot
is JPEG at a fixed quality: measured in ``bench/bench_phone.py``, it is ~10x cheaper than Pillow's default PNG at this
size and keeps text legible; :data:`IMAGE_FORMAT` says which.
"""

from __future__ import annotations

import io
import threading
from collections import OrderedDict

from PIL import Image, ImageDraw

from environments.phone.fonts import font, line_height

IMAGE_FORMAT = "jpeg"
JPEG_QUALITY = 88
_DIM = [int(v * 0.42) for v in range(256)] * 3
# encoded screens by (width, height, format, ops), for every Renderer of the process
_SCREENS: OrderedDict[tuple, bytes] = OrderedDict()
_SCREENS_LOCK = threading.Lock()
SHARED_SCREENS = 256  # the shared cache holds at least this many (or a renderer's cache_size)


class Renderer:
    def __init__(self, width: int, height: int, cache_size: int = 96, image_format: str = IMAGE_FORMAT):
        if image_format not in ("jpeg", "png"):
            raise ValueError("image_format must be 'jpeg' or 'png'")
        self.width, self.height = width, height
        self.image_format = image_format
        self._cache_size = cache_size
        self._masks: dict[tuple[str, int], Image.Image] = {}
        self._groups: dict[tuple, Image.Image] = {}
        self.hits = self.misses = 0

    def encode(self, ops: tuple) -> bytes:
        """The encoded screenshot for ``ops`` (cached by the operations themselves, unless
        ``cache_size`` is 0: then painted every time)."""
        if self._cache_size <= 0:
            self.misses += 1
            return self.to_bytes(self.paint(ops))
        key = (self.width, self.height, self.image_format, ops)
        with _SCREENS_LOCK:
            data = _SCREENS.get(key)
            if data is not None:
                _SCREENS.move_to_end(key)
        if data is not None:
            self.hits += 1
            return data
        self.misses += 1
        data = self.to_bytes(self.paint(ops))  # outside the lock: other phones go on meanwhile
        with _SCREENS_LOCK:
            _SCREENS[key] = data
            while len(_SCREENS) > max(SHARED_SCREENS, self._cache_size):
                _SCREENS.popitem(last=False)
        return data

    def to_bytes(self, im: Image.Image) -> bytes:
        """The image encoded in the renderer's format (JPEG, or PNG at compression level 1)."""
        buf = io.BytesIO()
        if self.image_format == "jpeg":
            im.save(buf, "JPEG", quality=JPEG_QUALITY)
        else:
            im.save(buf, "PNG", compress_level=1)
        return buf.getvalue()

    def paint(self, ops: tuple, size: tuple[int, int] | None = None) -> Image.Image:
        """A new RGB image of ``size`` (the screen's by default) with the drawing ``ops`` painted."""
        im = Image.new("RGB", size or (self.width, self.height))
        self._paint_into(im, ops, (0, 0))
        return im

    def _paint_into(self, im: Image.Image, ops, origin: tuple[int, int]) -> None:
        ox, oy = origin
        draw = ImageDraw.Draw(im)
        for op in ops:
            kind = op[0]
            if kind == "rect":
                _, (left, t, r, b), fill, radius, outline, width = op
                box = (left - ox, t - oy, r - ox - 1, b - oy - 1)
                if box[2] < box[0] or box[3] < box[1]:
                    continue
                if radius:
                    draw.rounded_rectangle(box, radius=radius, fill=fill, outline=outline, width=width)
                else:
                    draw.rectangle(box, fill=fill, outline=outline, width=width)
            elif kind == "text":
                _, x, y, s, size, fill = op
                mask = self._mask(s, size)
                if mask is not None:
                    im.paste(fill, (x - ox, y - oy, x - ox + mask.width, y - oy + mask.height), mask)
            elif kind == "circle":
                _, cx, cy, r, fill = op
                draw.ellipse((cx - r - ox, cy - r - oy, cx + r - ox, cy + r - oy), fill=fill)
            elif kind == "ring":
                _, cx, cy, r, fill, width = op
                draw.ellipse((cx - r - ox, cy - r - oy, cx + r - ox, cy + r - oy), outline=fill, width=width)
            elif kind == "line":
                _, x1, y1, x2, y2, fill, width = op
                draw.line((x1 - ox, y1 - oy, x2 - ox, y2 - oy), fill=fill, width=width)
            elif kind == "tri":  # the Back glyph of the navigation bar
                _, cx, cy, r, fill = op
                pts = [(cx + r - ox, cy - r - oy), (cx + r - ox, cy + r - oy), (cx - r - ox, cy - oy)]
                draw.polygon(pts, outline=fill, width=max(2, r // 5))
            elif kind == "arrow":  # "Navigate up"
                _, cx, cy, r, fill = op
                w = max(3, r // 4)
                draw.line((cx - r - ox, cy - oy, cx + r - ox, cy - oy), fill=fill, width=w)
                draw.line((cx - r - ox, cy - oy, cx - ox, cy - r - oy), fill=fill, width=w)
                draw.line((cx - r - ox, cy - oy, cx - ox, cy + r - oy), fill=fill, width=w)
            elif kind == "cross":
                _, cx, cy, r, fill, w = op
                draw.line((cx - r - ox, cy - r - oy, cx + r - ox, cy + r - oy), fill=fill, width=w)
                draw.line((cx - r - ox, cy + r - oy, cx + r - ox, cy - r - oy), fill=fill, width=w)
            elif kind == "wedge":  # the Wi-Fi glyph
                _, cx, cy, r, fill = op
                draw.pieslice((cx - r - ox, cy - r - oy, cx + r - ox, cy + r - oy), 225, 315, fill=fill)
            elif kind == "dim":  # the scrim behind a dialog or menu
                im.paste(im.point(_DIM))
            elif kind == "group":
                _, key, (left, t, r, b), sub = op
                tile = self._groups.get(key)
                if tile is None:
                    tile = Image.new("RGB", (r - left, b - t))
                    self._paint_into(tile, sub, (left, t))
                    self._groups[key] = tile
                im.paste(tile, (left - ox, t - oy))
            else:  # pragma: no cover - a layout bug
                raise ValueError(f"unknown draw operation {kind!r}")

    def _mask(self, s: str, size: int) -> Image.Image | None:
        key = (s, size)
        mask = self._masks.get(key)
        if mask is None:
            f = font(size)
            w = int(f.getlength(s)) + 2
            if w <= 2:
                return None
            mask = Image.new("L", (w, line_height(size)))
            ImageDraw.Draw(mask).text((0, 0), s, font=f, fill=255, anchor="la")
            if len(self._masks) > 20000:
                self._masks.clear()
            self._masks[key] = mask
        return mask
