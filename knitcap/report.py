"""A small report builder: one self-contained HTML file (figures embedded) and the same as Markdown.

Figures are PNG files written beside the report; the HTML embeds them as base64 so that the one
file can be mailed or archived, the Markdown links them. Every number goes into a table with the
command that produced it, so a reader can redo each stage.
"""

from __future__ import annotations

import base64
import html
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from knitcap.fileio import write_bytes_atomic


@dataclass(frozen=True)
class Number:
    """One measured number of the report."""

    name: str
    value: Any
    unit: str = ""
    command: str = ""
    paper: str = ""


@dataclass
class Section:
    title: str
    paragraphs: list[str] = field(default_factory=list)
    figures: list[tuple[Path, str]] = field(default_factory=list)
    tables: list[tuple[list[str], list[list[Any]]]] = field(default_factory=list)


def _fmt(value: Any) -> str:
    """A number as a table shows it: a float to 4 significant digits, a list of floats (control
    points, ...) at full precision, so that it can be pasted into a command."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if value is None:
        return "–"
    if isinstance(value, list | tuple) and value and all(isinstance(x, float) for x in value):
        return "[" + ", ".join(repr(x) for x in value) + "]"
    return str(value)


@dataclass
class Report:
    """Sections of text, figures and tables, plus the table of every number."""

    title: str
    intro: str = ""
    sections: list[Section] = field(default_factory=list)
    numbers: list[Number] = field(default_factory=list)

    def section(self, title: str) -> Section:
        sec = Section(title)
        self.sections.append(sec)
        return sec

    def number(self, name: str, value: Any, unit: str = "", command: str = "", paper: str = "") -> None:
        self.numbers.append(Number(name, value, unit, command, paper))

    # ------------------------------------------------------------------ Markdown
    def to_markdown(self, base: Path) -> str:
        lines = [f"# {self.title}", ""]
        if self.intro:
            lines += [self.intro, ""]
        for sec in self.sections:
            lines += [f"## {sec.title}", ""]
            for p in sec.paragraphs:
                lines += [p, ""]
            for header, rows in sec.tables:
                lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
                lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
                lines.append("")
            for path, caption in sec.figures:
                rel = os.path.relpath(path, base)
                lines += [f"![{caption}]({rel})", "", f"*{caption}*", ""]
        if self.numbers:
            lines += [
                "## Every number and the command that produced it",
                "",
                "| quantity | value | unit | paper | command |",
                "|---|---|---|---|---|",
            ]
            for n in self.numbers:
                cmd = f"`{n.command}`" if n.command else ""
                lines.append(f"| {n.name} | {_fmt(n.value)} | {n.unit} | {n.paper} | {cmd} |")
            lines.append("")
        return "\n".join(lines)

    # ------------------------------------------------------------------ HTML
    def to_html(self) -> str:
        esc = html.escape
        parts = [
            "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
            f"<title>{esc(self.title)}</title>",
            "<style>body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
            "color:#222}img{max-width:100%;border:1px solid #ddd}table{border-collapse:collapse;margin:1em 0}"
            "td,th{border:1px solid #ccc;padding:.3em .6em;text-align:left}th{background:#f3f3f3}"
            "code{background:#f6f6f6;padding:0 .2em}figcaption{color:#555;font-size:.9em}",
            "</style></head><body>",
            f"<h1>{esc(self.title)}</h1>",
        ]
        if self.intro:
            parts.append(f"<p>{esc(self.intro)}</p>")
        for sec in self.sections:
            parts.append(f"<h2>{esc(sec.title)}</h2>")
            parts += [f"<p>{esc(p)}</p>" for p in sec.paragraphs]
            for header, rows in sec.tables:
                parts.append("<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
                parts += ["<tr>" + "".join(f"<td>{esc(_fmt(v))}</td>" for v in row) + "</tr>" for row in rows]
                parts.append("</table>")
            for path, caption in sec.figures:
                data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
                mime = "image/gif" if str(path).endswith(".gif") else "image/png"
                parts.append(
                    f"<figure><img alt='{esc(caption)}' src='data:{mime};base64,{data}'>"
                    f"<figcaption>{esc(caption)}</figcaption></figure>"
                )
        if self.numbers:
            parts.append(
                "<h2>Every number and the command that produced it</h2><table><tr><th>quantity</th>"
                "<th>value</th><th>unit</th><th>paper</th><th>command</th></tr>"
            )
            for n in self.numbers:
                parts.append(
                    f"<tr><td>{esc(n.name)}</td><td>{esc(_fmt(n.value))}</td><td>{esc(n.unit)}</td>"
                    f"<td>{esc(n.paper)}</td><td><code>{esc(n.command)}</code></td></tr>"
                )
            parts.append("</table>")
        parts.append("</body></html>")
        return "\n".join(parts)

    def write(self, out: Path, stem: str = "report") -> tuple[Path, Path]:
        """Write ``out/STEM.html`` and ``out/STEM.md``; returns both paths."""
        out.mkdir(parents=True, exist_ok=True)
        html_path, md_path = out / f"{stem}.html", out / f"{stem}.md"
        write_bytes_atomic(self.to_html().encode("utf-8"), html_path)
        write_bytes_atomic(self.to_markdown(out).encode("utf-8"), md_path)
        return html_path, md_path
