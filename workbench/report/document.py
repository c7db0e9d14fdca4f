"""The report's document model and its two renderings: self-contained HTML and Markdown.

A report is a list of blocks (headings, paragraphs, tables, figures, collapsible groups); the
sections in :mod:`workbench.report.render` only append blocks, so both renderings always hold
the same content.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl


@dataclass
class Block:
    kind: str  # "h2" | "h3" | "p" | "table" | "figure" | "details_open" | "details_close"
    text: str = ""
    table: pl.DataFrame | None = None
    png: bytes = b""
    name: str = ""


@dataclass
class Report:
    title: str
    blocks: list[Block] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def h2(self, text: str) -> None:
        self.blocks.append(Block("h2", text))

    def h3(self, text: str) -> None:
        self.blocks.append(Block("h3", text))

    def p(self, text: str) -> None:
        self.blocks.append(Block("p", text))

    def table(self, df: pl.DataFrame) -> None:
        self.blocks.append(Block("table", table=df))

    def figure(self, png: bytes, name: str, caption: str) -> None:
        """A figure; its caption says what the figure shows and what to look at."""
        self.blocks.append(Block("figure", text=caption, png=png, name=name))

    @contextmanager
    def details(self, summary: str) -> Iterator[None]:
        """Blocks appended inside the ``with`` are collapsed under ``summary`` (``<details>``)."""
        self.blocks.append(Block("details_open", summary))
        try:
            yield
        finally:
            self.blocks.append(Block("details_close"))

    def figures(self) -> dict[str, bytes]:
        return {b.name: b.png for b in self.blocks if b.kind == "figure"}

    def headings(self) -> list[str]:
        """The section titles (h2) in order."""
        return [b.text for b in self.blocks if b.kind == "h2"]


def format_cell(value: Any) -> str:
    """A table cell as text."""
    if value is None:
        return ""
    if isinstance(value, float):
        if np.isnan(value):
            return "n/a"
        # Six significant digits: confidence levels such as 0.99999 must not print as "1"
        # (the tables round their own metrics before they get here).
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.6g}"
    if isinstance(value, list):
        return ", ".join(map(str, value))
    return str(value)


def _markdown_table(df: pl.DataFrame) -> list[str]:
    if df.height == 0:
        return ["(no rows)", ""]
    lines = ["| " + " | ".join(df.columns) + " |", "|" + "|".join("---" for _ in df.columns) + "|"]
    for row in df.iter_rows():
        lines.append("| " + " | ".join(format_cell(v).replace("|", "\\|") for v in row) + " |")
    return [*lines, ""]


def to_markdown(report: Report, figure_dir: str) -> str:
    """The Markdown twin; figures are linked as ``<figure_dir>/<name>.png``; collapsible groups
    are HTML ``<details>`` (GitHub and most renderers show Markdown inside them)."""
    lines = [f"# {report.title}", ""]
    for block in report.blocks:
        if block.kind == "h2":
            lines += [f"## {block.text}", ""]
        elif block.kind == "h3":
            lines += [f"### {block.text}", ""]
        elif block.kind == "p":
            lines += [block.text, ""]
        elif block.kind == "figure":
            lines += [f"![{block.text}]({figure_dir}/{block.name}.png)", "", f"*{block.text}*", ""]
        elif block.kind == "table" and block.table is not None:
            lines += _markdown_table(block.table)
        elif block.kind == "details_open":
            lines += ["<details>", f"<summary>{html.escape(block.text)}</summary>", ""]
        elif block.kind == "details_close":
            lines += ["</details>", ""]
    return "\n".join(lines)


_CSS = """
body{font-family:system-ui,sans-serif;max-width:1360px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:12px;margin:0.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f0f0f0}
td:first-child,th:first-child{text-align:left}img{max-width:100%}
figcaption{font-size:13px;color:#444;max-width:1000px}
h2{border-bottom:1px solid #ddd;padding-bottom:0.2em;margin-top:1.6em}
details{margin:0.4em 0}summary{cursor:pointer;font-weight:600}
.answer{font-size:15px;line-height:1.45;max-width:1000px}
"""


def _html_table(df: pl.DataFrame) -> str:
    if df.height == 0:
        return "<p>(no rows)</p>"
    head = "".join(f"<th>{html.escape(c)}</th>" for c in df.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(format_cell(v))}</td>" for v in row) + "</tr>"
        for row in df.iter_rows()
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _html_block(block: Block) -> str:
    text = html.escape(block.text)
    if block.kind in ("h2", "h3"):
        return f"<{block.kind}>{text}</{block.kind}>"
    if block.kind == "p":
        return f"<p>{text}</p>"
    if block.kind == "figure":
        data = base64.b64encode(block.png).decode("ascii")
        return (
            f"<figure><img alt='{text}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{text}</figcaption></figure>"
        )
    if block.kind == "table" and block.table is not None:
        return _html_table(block.table)
    if block.kind == "details_open":
        return f"<details><summary>{text}</summary>"
    if block.kind == "details_close":
        return "</details>"
    return ""


def to_html(report: Report) -> str:
    """One self-contained HTML file: styles inline, figures as base64 PNG."""
    title = html.escape(report.title)
    out = [
        "<!DOCTYPE html>",
        "<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{title}</title><style>{_CSS}</style></head><body>",
        f"<h1>{title}</h1>",
    ]
    out += [_html_block(block) for block in report.blocks]
    out.append("</body></html>")
    return "\n".join(out)
