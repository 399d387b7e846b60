"""Colours and sizes, in 1080-pixel-wide design units scaled to the phone's width."""

from __future__ import annotations

COLORS: dict[str, tuple[int, int, int]] = {
    "bg": (250, 250, 252),
    "ink": (28, 28, 34),
    "grey": (110, 112, 122),
    "light": (232, 233, 238),
    "divider": (222, 223, 228),
    "white": (255, 255, 255),
    "accent": (26, 115, 232),
    "danger": (211, 47, 47),
    "blue": (33, 110, 220),
    "green": (46, 150, 80),
    "teal": (0, 137, 123),
    "orange": (239, 128, 20),
    "red": (214, 58, 58),
    "purple": (123, 72, 196),
    "pink": (208, 66, 130),
    "indigo": (63, 81, 181),
    "brown": (121, 85, 72),
    "slate": (84, 98, 120),
    "yellow": (230, 180, 20),
    "map": (228, 236, 222),
    "road": (255, 255, 255),
    "water": (170, 205, 235),
    "kbd": (214, 217, 224),
    "key": (255, 255, 255),
    "keyink": (40, 40, 48),
    "bubble_in": (233, 235, 242),
    "bubble_out": (33, 110, 220),
    "statusbar": (240, 240, 244),
    "navbar": (20, 20, 24),
}

# design units (at 1080 px width)
STATUS_H = 84
NAV_H = 132
APPBAR_H = 168
TABS_H = 150
KEY_H = 150
KEYBOARD_H = 4 * KEY_H + 40
MARGIN = 48
ROW_H = 150
ROW_SUB_H = 190
BUTTON_H = 150
FIELD_H = 176
CHIPS_H = 130
BANNER_H = 250
SECTION_H = 88
MAP_H = 760

FONT = {"title": 56, "appbar": 54, "body": 44, "sub": 36, "caption": 34, "price": 52,
        "button": 44, "key": 50, "status": 34, "icon": 46, "big": 64}
