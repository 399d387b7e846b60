"""UI trees as ``uiautomator dump`` XML, both ways.

The virtual phone exports its elements in the exact shape a device's ``uiautomator dump``
produces, and the ADB environment parses a real device's dump with the same
:func:`parse_uiautomator_xml`, so both environments hand agents the same kind of tree.

Elements are written as a flat sequence of ``<node>`` children of ``<hierarchy>`` (the
virtual phone's tree is flat); parsing a real, nested dump yields every node in document
order.  Attribute values are escaped for XML, including control characters that XML 1.0
cannot carry at all (these are dropped, as uiautomator itself does).
"""

from __future__ import annotations

import functools
import re
import xml.etree.ElementTree as ET
from typing import Iterable
from xml.sax.saxutils import escape

from m2core.environment import UIElement

XML_HEADER = "<?xml version='1.0' encoding='UTF-8' standalone='yes' ?>"
_BOUNDS = re.compile(r"^\[(-?\d+),(-?\d+)\]\[(-?\d+),(-?\d+)\]$")
# characters XML 1.0 cannot represent, even escaped
_INVALID_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")
_ENTITIES = {'"': "&quot;", "\n": "&#10;", "\r": "&#13;", "\t": "&#9;"}


class UITreeError(ValueError):
    """A UI dump that is not uiautomator XML; the message says what is wrong."""


def xml_safe(text: str) -> str:
    """``text`` without the characters XML 1.0 cannot carry (what survives a round trip)."""
    return _INVALID_XML.sub("", text)


def _attr(value: str) -> str:
    return escape(xml_safe(value), _ENTITIES)


def _bool(value: bool) -> str:
    return "true" if value else "false"


def to_uiautomator_xml(elements: Iterable[UIElement], rotation: int = 0) -> str:
    """The elements as one ``uiautomator dump`` document."""
    if isinstance(elements, tuple):  # an observation's (hashable): a search records the same screens often
        return _cached_xml(elements, rotation)
    return _xml(elements, rotation)


@functools.lru_cache(maxsize=2048)
def _cached_xml(elements: tuple[UIElement, ...], rotation: int) -> str:
    return _xml(elements, rotation)


def _xml(elements: Iterable[UIElement], rotation: int) -> str:
    parts = [XML_HEADER, f'<hierarchy rotation="{int(rotation)}">']
    for i, e in enumerate(elements):
        left, t, r, b = e.bounds
        parts.append(
            f'<node index="{i}" text="{_attr(e.text)}" resource-id="{_attr(e.resource_id)}" '
            f'class="{_attr(e.class_name)}" package="{_attr(e.package)}" content-desc="{_attr(e.content_desc)}" '
            f'checkable="{_bool(e.checkable)}" checked="{_bool(e.checked)}" clickable="{_bool(e.clickable)}" '
            f'enabled="{_bool(e.enabled)}" focusable="{_bool(e.clickable or e.editable)}" '
            f'focused="{_bool(e.focused)}" scrollable="{_bool(e.scrollable)}" '
            f'long-clickable="{_bool(e.long_clickable)}" password="false" selected="{_bool(e.selected)}" '
            f'bounds="[{left},{t}][{r},{b}]" />'
        )
    parts.append("</hierarchy>")
    return "".join(parts)


_EDITABLE_CLASSES = ("EditText", "AutoCompleteTextView", "SearchView$SearchAutoComplete")


def parse_uiautomator_xml(xml: str | bytes) -> tuple[UIElement, ...]:
    """Every ``<node>`` of a ``uiautomator dump`` as a :class:`UIElement`, in document order.

    Raises :class:`UITreeError` for text that is not a uiautomator hierarchy.
    """
    if isinstance(xml, bytes):
        xml = xml.decode("utf-8", errors="replace")
    start = xml.find("<?xml")
    if start > 0:  # `uiautomator dump /dev/tty` prints a status line after the document
        xml = xml[start:]
    end = xml.rfind("</hierarchy>")
    if end >= 0:
        xml = xml[: end + len("</hierarchy>")]
    try:
        root = ET.fromstring(xml.encode("utf-8"))
    except ET.ParseError as err:
        raise UITreeError(f"UI dump is not well-formed XML: {err}") from None
    if root.tag != "hierarchy":
        raise UITreeError(f"UI dump's root is <{root.tag}>, expected <hierarchy>")
    out = []
    for node in root.iter("node"):
        a = node.attrib
        m = _BOUNDS.match(a.get("bounds", ""))
        if m is None:
            raise UITreeError(f"node has bad bounds {a.get('bounds')!r}; expected [l,t][r,b]")
        left, t, r, b = (int(v) for v in m.groups())
        cls = a.get("class", "")
        flag = lambda k: a.get(k, "false") == "true"  # noqa: E731
        out.append(UIElement(
            bounds=(left, t, r, b), text=a.get("text", ""), content_desc=a.get("content-desc", ""),
            resource_id=a.get("resource-id", ""), class_name=cls, package=a.get("package", ""),
            clickable=flag("clickable"), long_clickable=flag("long-clickable"),
            editable=cls.endswith(_EDITABLE_CLASSES) or flag("editable"),
            scrollable=flag("scrollable"), checkable=flag("checkable"), checked=flag("checked"),
            focused=flag("focused"), enabled=a.get("enabled", "true") == "true", selected=flag("selected"),
        ))
    return tuple(out)


__all__ = ["UITreeError", "parse_uiautomator_xml", "to_uiautomator_xml", "xml_safe"]
