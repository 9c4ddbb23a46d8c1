"""The report as blocks (headings, paragraphs, tables, figures), rendered to Markdown and HTML."""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "Block",
    "CodeBlock",
    "Contents",
    "Heading",
    "Image",
    "Paragraph",
    "Table",
    "contents",
    "plain",
    "to_html",
    "to_markdown",
]


@dataclass(frozen=True)
class Heading:
    """A section heading (level 1-4; the contents list levels 2 and 3)."""

    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    """A paragraph; backtick spans are code."""

    text: str


@dataclass(frozen=True)
class Table:
    """A table of preformatted cells."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Image:
    """A PNG figure, ``file`` relative to the report directory, with alt text and caption."""

    file: str
    alt: str
    caption: str


@dataclass(frozen=True)
class CodeBlock:
    """Verbatim text."""

    text: str
    language: str = ""


@dataclass(frozen=True)
class Contents:
    """A table of contents: each level-2 heading with the level-3 headings under it."""

    sections: tuple[tuple[Heading, tuple[Heading, ...]], ...]


Block = Heading | Paragraph | Table | Image | CodeBlock | Contents


def contents(blocks: Sequence[Block]) -> Contents:
    """The table of contents of ``blocks`` (headings of level 2 and 3)."""
    sections: list[tuple[Heading, list[Heading]]] = []
    for block in blocks:
        if isinstance(block, Heading) and block.level == 2:
            sections.append((block, []))
        elif isinstance(block, Heading) and block.level == 3 and sections:
            sections[-1][1].append(block)
    return Contents(tuple((head, tuple(subs)) for head, subs in sections))


def slug(text: str) -> str:
    """A heading's anchor as GitHub makes it: lower case, code marks and punctuation dropped,
    spaces as hyphens."""
    text = re.sub(r"[^\w\- ]", "", plain(text).lower())
    return text.replace(" ", "-")


def anchors(blocks: Sequence[Block]) -> dict[int, str]:
    """Each heading's anchor (by ``id`` of the block), ``-1``, ``-2``… added to repeats."""
    seen: dict[str, int] = {}
    out = {}
    for block in blocks:
        if isinstance(block, Heading):
            base = slug(block.text)
            count = seen.get(base, 0)
            seen[base] = count + 1
            out[id(block)] = f"{base}-{count}" if count else base
    return out


def plain(text: str) -> str:
    """``text`` without Markdown code marks, for figure titles and alt text."""
    return text.replace("`", "")


def markdown_cell(text: str) -> str:
    """A table cell safe inside a Markdown pipe table."""
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_contents(block: Contents, links: dict[int, str]) -> str:
    """A nested list of links: a section per line, its subsections on one line beneath."""
    lines = []
    for head, subs in block.sections:
        lines.append(f"- [{plain(head.text)}](#{links[id(head)]})")
        if subs:
            lines.append("  " + " · ".join(f"[{plain(s.text)}](#{links[id(s)]})" for s in subs))
    return "\n".join(lines)


def markdown_block(block: Block, links: dict[int, str]) -> str:
    """One block as Markdown (``links``: the headings' anchors)."""
    match block:
        case Heading(level, text):
            return f"{'#' * level} {text}"
        case Paragraph(text):
            return text
        case Table(header, rows):
            lines = [header, tuple("---" for _ in header), *rows]
            return "\n".join("| " + " | ".join(map(markdown_cell, line)) + " |" for line in lines)
        case Image(file, alt, caption):
            return f"![{alt}]({file})\n\n{caption}"
        case CodeBlock(text, language):
            return f"```{language}\n{text.rstrip()}\n```"
        case Contents():
            return markdown_contents(block, links)
    raise TypeError(f"not a report block: {block!r}")


def to_markdown(blocks: Sequence[Block]) -> str:
    """The report as Markdown."""
    links = anchors(blocks)
    return "\n\n".join(markdown_block(block, links) for block in blocks) + "\n"


def inline_html(text: str) -> str:
    """Escape ``text`` for HTML, turning backtick spans into ``<code>``."""
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", html.escape(text))


TEXT_COLUMN = "quantity"
"""The column of a table that holds words (given room in HTML, so it needs few lines)."""
HYPHENATED = re.compile(r"[^\s`]*-[^\s`]*")
"""A word with a hyphen: a number such as ``-3.607e-06`` or ``2.5e-4``, or ``impso-nftsm``."""


def cell_html(text: str) -> str:
    """A table cell as HTML that wraps only at spaces: a browser breaks a line after any
    hyphen, so every word holding one is a span that never wraps."""
    spans = HYPHENATED.sub(lambda m: f'<span class="n">{m[0]}</span>', html.escape(text))
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", spans)


def data_uri(file: Path) -> str:
    """A PNG file as a base64 ``data:`` URI."""
    return "data:image/png;base64," + base64.b64encode(file.read_bytes()).decode("ascii")


def html_contents(block: Contents, links: dict[int, str]) -> str:
    """The table of contents as a list of links, each section's subsections beneath it."""

    def link(head: Heading) -> str:
        return f'<a href="#{links[id(head)]}">{inline_html(head.text)}</a>'

    items = []
    for head, subs in block.sections:
        inner = " · ".join(link(s) for s in subs)
        items.append(
            f"<li>{link(head)}" + (f"<br><small>{inner}</small>" if inner else "") + "</li>"
        )
    return f'<nav><ul class="toc">{"".join(items)}</ul></nav>'


def html_block(block: Block, root: Path, links: dict[int, str]) -> str:
    """One block as HTML; images are embedded from ``root / block.file``, headings carry the
    anchors ``links`` gives them."""
    match block:
        case Heading(level, text):
            return f'<h{level} id="{links[id(block)]}">{inline_html(text)}</h{level}>'
        case Paragraph(text):
            return f"<p>{inline_html(text)}</p>"
        case Table(header, rows):
            head = "".join(f"<th>{cell_html(cell)}</th>" for cell in header)
            wide = [' class="q"' if name == TEXT_COLUMN else "" for name in header]
            body = "".join(
                "<tr>"
                + "".join(f"<td{c}>{cell_html(cell)}</td>" for c, cell in zip(wide, row))
                + "</tr>"
                for row in rows
            )
            table = f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
            return f'<div class="wide">{table}</div>'  # a table wider than the page scrolls
        case Image(file, alt, caption):
            return (
                f'<figure><img src="{data_uri(root / file)}" alt="{html.escape(alt)}">'
                f"<figcaption>{inline_html(caption)}</figcaption></figure>"
            )
        case CodeBlock(text, _):
            return f"<pre><code>{html.escape(text.rstrip())}</code></pre>"
        case Contents():
            return html_contents(block, links)
    raise TypeError(f"not a report block: {block!r}")


HTML_STYLE = (
    "body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em;line-height:1.4}"
    ".wide{overflow-x:auto}"
    "table{border-collapse:collapse;margin:1em 0;font-size:.9em}"
    "th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}"
    "th:first-child,td:first-child{text-align:left}"
    "img{max-width:100%}figcaption{font-style:italic}pre{background:#f4f4f4;padding:.6em}"
    ".n{white-space:nowrap}.q{min-width:9em}.toc li{margin:.3em 0}"
)


def to_html(blocks: Sequence[Block], root: Path, title: str) -> str:
    """The report as one self-contained HTML page (figures embedded as data URIs)."""
    links = anchors(blocks)
    body = "\n".join(html_block(block, root, links) for block in blocks)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{HTML_STYLE}</style>\n</head>\n"
        f"<body>\n{body}\n</body>\n</html>\n"
    )
