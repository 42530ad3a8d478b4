"""The report's HTML: escaping, tables, figures and the page, with its style inline.

Everything a page needs is in it or beside it: no script, no web font, no link to the
network; images are PNG files in the report folder, named relatively.
"""

from __future__ import annotations

import html
from collections.abc import Iterable, Sequence
from dataclasses import dataclass


class Markup(str):
    """A string already in HTML: inserted as it is (any other value is escaped)."""

    __slots__ = ()


def esc(value: object) -> Markup:
    """`value` as HTML text (a `Markup` is kept as it is)."""
    if isinstance(value, Markup):
        return value
    return Markup(html.escape(str(value), quote=True))


def join(parts: Iterable[object], sep: str = "") -> Markup:
    """The parts, each escaped unless `Markup`, joined."""
    return Markup(sep.join(esc(p) for p in parts))


def tag(name: str, content: object = "", **attributes: object) -> Markup:
    """`<name attributes>content</name>`; `class_` gives the class attribute."""
    attrs = "".join(
        f' {key.rstrip("_").replace("_", "-")}="{esc(value)}"'
        for key, value in attributes.items()
        if value is not None
    )
    return Markup(f"<{name}{attrs}>{esc(content)}</{name}>")


def paragraph(*parts: object, class_: str | None = None) -> Markup:
    return tag("p", join(parts), class_=class_)


def missing(text: object) -> Markup:
    """A line saying what is not there (shown in the page's colour for it)."""
    return paragraph(text, class_="missing")


def table(
    headers: Sequence[object] | None,
    rows: Iterable[Sequence[object]],
    *,
    class_: str | None = None,
) -> Markup:
    """A table (no header row when `headers` is None); cells are escaped unless `Markup`;
    numbers are right-aligned."""
    head = tag("tr", join(tag("th", h) for h in headers)) if headers else Markup("")
    body = []
    for row in rows:
        cells = [
            tag("td", cell, class_="num" if isinstance(cell, int | float) else None) for cell in row
        ]
        body.append(tag("tr", join(cells)))
    thead = tag("thead", head) if headers else Markup("")
    return tag("table", Markup(thead + tag("tbody", join(body))), class_=class_)


def figure(
    src: str, caption: object, *, alt: str, full_size: bool = False, width: int | None = None
) -> Markup:
    """An image of the report folder (`src` relative) with its caption; `full_size`: never
    shrunk to the page; `width`: shown that many pixels wide (sharp when enlarged)."""
    size = f' width="{width}" class="full zoom"' if width else ""
    image = Markup(
        f'<img src="{esc(src)}" alt="{esc(alt)}"'
        + (size or (' class="full"' if full_size else ""))
        + ">"
    )
    return tag("figure", Markup(image + tag("figcaption", caption)))


def number(value: float | None, digits: int = 2, unit: str = "") -> str:
    """`value` with `digits` decimals and its unit, or a dash."""
    if value is None or value != value:
        return "-"
    return f"{value:,.{digits}f}" + (f" {unit}" if unit else "")


def percent(value: float | None, digits: int = 1) -> str:
    """A share (0 to 1) as a percentage, or a dash."""
    return "-" if value is None or value != value else f"{100 * value:.{digits}f} %"


@dataclass(frozen=True)
class Section:
    """One section of the page: its anchor, its title and its HTML."""

    anchor: str
    title: str
    body: Markup


STYLE = """
body { font-family: sans-serif; margin: 0 auto; max-width: 1400px; padding: 0 1.5em 3em;
  color: #1d2327; background: #fff; line-height: 1.4; }
h1 { margin-top: 0.8em; } h2, h3 { scroll-margin-top: 3em; }
h2 { border-bottom: 2px solid #d0d7de; padding-bottom: 0.2em; margin-top: 2em; }
h3 { margin-top: 1.6em; }
nav { position: sticky; top: 0; background: #f6f8fa; padding: 0.5em 0.8em;
  border-bottom: 1px solid #d0d7de; }
nav a { margin-right: 1.2em; color: #0b57a4; text-decoration: none; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #d0d7de; padding: 0.25em 0.6em; text-align: left;
  vertical-align: top; }
th { background: #f6f8fa; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.error td { background: #ffebe9; }
figure { margin: 1em 0; } figcaption { color: #57606a; font-size: 0.9em; max-width: 70em; }
img { max-width: 100%; height: auto; border: 1px solid #d0d7de; }
img.full { max-width: none; } img.zoom { image-rendering: pixelated; }
.frames { display: flex; flex-wrap: wrap; gap: 0 1.5em; overflow-x: auto; }
.frames figure { margin: 0.5em 0; } p.caption { color: #57606a; font-size: 0.9em; }
.missing { color: #9a3412; } .failed { color: #b42318; font-weight: bold; }
.ok { color: #1a7f37; } .nowrap { white-space: nowrap; } code, pre { font-size: 0.9em; }
pre { white-space: pre-wrap; background: #f6f8fa; padding: 0.5em; }
.summary { background: #fff8c5; border: 1px solid #d4a72c; padding: 0.4em 1em; }
"""


def page(
    title: str, subtitle: Markup, sections: Sequence[Section], missing_items: Sequence[str]
) -> str:
    """The whole page: title, navigation, what is missing, then the sections."""
    nav = tag("nav", join(tag("a", s.title, href=f"#{s.anchor}") for s in sections))
    summary = Markup("")
    if missing_items:
        items = join(tag("li", item) for item in missing_items)
        summary = tag(
            "div",
            Markup(tag("strong", "Missing or not done:") + tag("ul", items)),
            class_="summary",
        )
    body = join(Markup(tag("h2", s.title, id=s.anchor) + s.body) for s in sections)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        '<link rel="icon" href="data:,">\n'
        f"<title>{esc(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        f"{nav}\n{tag('h1', title)}\n{subtitle}\n{summary}\n{body}\n</body>\n</html>\n"
    )
