"""uiautomator XML: the exact dump shape, escaping, and a lossless round trip."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from environments.phone import VirtualPhone, instantiate
from m2core.environment import UIElement
from m2core.uitree import UITreeError, parse_uiautomator_xml, to_uiautomator_xml, xml_safe

text = st.text(alphabet=st.characters(codec="utf-8"), max_size=30).map(xml_safe) | st.sampled_from(
    ['<b>&amp;"quoted"</b>', "it's", "a\nb\tc", "  spaced  ", "Ünïcødé ✓ 日本語", "&#10;", "]]>"])


@st.composite
def elements(draw):
    left, t = draw(st.integers(0, 2000)), draw(st.integers(0, 2000))
    editable = draw(st.booleans())
    return UIElement(
        bounds=(left, t, left + draw(st.integers(1, 500)), t + draw(st.integers(1, 500))),
        text=draw(text), content_desc=draw(text), resource_id=draw(text),
        class_name="android.widget.EditText" if editable else draw(st.sampled_from(
            ["android.widget.TextView", "android.widget.Button", "android.view.View"])),
        package=draw(st.sampled_from(["com.m2.maps", "com.android.systemui", ""])), editable=editable,
        **{k: draw(st.booleans()) for k in ("clickable", "long_clickable", "scrollable", "checkable", "checked",
                                            "focused", "enabled", "selected")})


@settings(max_examples=200, deadline=None)
@given(st.lists(elements(), max_size=8))
def test_round_trip(els):
    xml = to_uiautomator_xml(els)
    assert parse_uiautomator_xml(xml) == tuple(els)
    assert parse_uiautomator_xml(xml.encode()) == tuple(els)


def test_dump_shape_matches_uiautomator():
    phone = VirtualPhone()
    phone.reset(instantiate("messages.send_message", 0))
    xml = to_uiautomator_xml(phone.elements())
    assert xml.startswith("<?xml version='1.0' encoding='UTF-8' standalone='yes' ?><hierarchy rotation=\"0\"><node ")
    node = re.search(r"<node [^>]*/>", xml).group(0)
    names = re.findall(r' ([a-z-]+)="', node)
    assert names == ["index", "text", "resource-id", "class", "package", "content-desc", "checkable", "checked",
                     "clickable", "enabled", "focusable", "focused", "scrollable", "long-clickable", "password",
                     "selected", "bounds"]
    assert parse_uiautomator_xml(xml) == phone.elements()


def test_parses_a_nested_real_dump_with_trailing_status():
    real = ("<?xml version='1.0' encoding='UTF-8' standalone='yes' ?><hierarchy rotation=\"0\">"
            '<node index="0" text="" resource-id="" class="android.widget.FrameLayout" package="com.android.settings" '
            'content-desc="" checkable="false" checked="false" clickable="false" enabled="true" focusable="false" '
            'focused="false" scrollable="false" long-clickable="false" password="false" selected="false" '
            'bounds="[0,0][1080,2400]"><node index="0" text="Wi‑Fi &amp; network" resource-id="android:id/title" '
            'class="android.widget.TextView" package="com.android.settings" content-desc="" checkable="false" '
            'checked="false" clickable="true" enabled="true" focusable="true" focused="false" scrollable="false" '
            'long-clickable="false" password="false" selected="false" bounds="[42,300][600,360]" /></node>'
            "</hierarchy>UI hierchary dumped to: /dev/tty")
    els = parse_uiautomator_xml(real)
    assert [e.text for e in els] == ["", "Wi‑Fi & network"]
    assert els[1].bounds == (42, 300, 600, 360) and els[1].clickable


@pytest.mark.parametrize("bad,reason", [("not xml", "not well-formed"), ("<root/>", "expected <hierarchy>"),
                                        ('<hierarchy><node bounds="[1,2]"/></hierarchy>', "bad bounds")])
def test_bad_dumps_say_why(bad, reason):
    with pytest.raises(UITreeError, match=reason):
        parse_uiautomator_xml(bad)
