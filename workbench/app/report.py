"""A report builder: sections of text, tables and figures, written as one self-contained HTML file
(figures embedded, opens with no server), a Markdown twin that links the PNG files, and one CSV per
table. Everything is written atomically, so an interrupted run never leaves a half-written report.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from workbench.core.io_utils import atomic_open, atomic_write_text

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{border-bottom:2px solid #345;padding-bottom:.2em}h2{margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.8em 0;font-size:.9em}th,td{border:1px solid #ccc;padding:.25em .6em;
text-align:right}th{background:#eef2f6}td:first-child,th:first-child{text-align:left}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.9em;color:#555}
.headline{display:flex;flex-wrap:wrap;gap:1em}.headline div{background:#eef2f6;padding:.6em 1em;
border-radius:6px}.headline b{display:block;font-size:1.4em}nav a{margin-right:1em}
.warning{background:#fff3cd;border:1px solid #e0a800;padding:.5em 1em;border-radius:6px;margin:.5em 0}
"""


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "item"


@dataclass
class _Table:
    name: str
    caption: str
    frame: pd.DataFrame
    float_format: str
    max_rows: int | None = None

    def shown(self) -> tuple[pd.DataFrame, str]:
        """The rows the page shows, and a note when the CSV holds more."""
        if self.max_rows is None or len(self.frame) <= self.max_rows:
            return self.frame, ""
        return self.frame.head(self.max_rows), f"first {self.max_rows} of {len(self.frame)} rows; all in "


@dataclass
class _Figure:
    name: str
    caption: str
    path: Path


@dataclass
class Section:
    title: str
    items: list[Any] = field(default_factory=list)


class Report:
    """Collects sections, then :meth:`write` puts report.html, report.md, CSVs and PNGs in ``out``.

    ``warnings`` are the page's first lines, under the title (a figure the reader must not trust).
    """

    def __init__(self, title: str, out: str | Path) -> None:
        self.title = title
        self.out = Path(out)
        self.headline: dict[str, str] = {}
        self.warnings: list[str] = []
        self.sections: list[Section] = []
        self._names: set[str] = set()

    def section(self, title: str) -> Section:
        sec = Section(title)
        self.sections.append(sec)
        return sec

    def _unique(self, name: str) -> str:
        base, n = _slug(name), 1
        name = base
        while name in self._names:
            n += 1
            name = f"{base}-{n}"
        self._names.add(name)
        return name

    def text(self, section: Section, text: str) -> None:
        section.items.append(str(text))

    def table(
        self,
        section: Section,
        name: str,
        frame: pd.DataFrame,
        caption: str = "",
        float_format: str = "{:.3f}",
        max_rows: int | None = None,
    ) -> str:
        """Add a table; it is also written, whole, as ``<name>.csv`` (the page shows ``max_rows``)."""
        name = self._unique(name)
        section.items.append(_Table(name, caption, frame, float_format, max_rows))
        return f"{name}.csv"

    def figure(self, section: Section, name: str, fig: Figure, caption: str = "") -> Path:
        """Save a matplotlib figure as ``<name>.png`` now (atomically) and add it to the section."""
        name = self._unique(name)
        path = self.out / f"{name}.png"
        with atomic_open(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")
        section.items.append(_Figure(name, caption, path))
        return path

    # --- writing -------------------------------------------------------------------------

    def _fmt(self, frame: pd.DataFrame, float_format: str) -> pd.DataFrame:
        def cell(v: Any) -> str:
            if isinstance(v, float):
                return "" if v != v else float_format.format(v)  # NaN -> empty
            return str(v)

        return frame.map(cell)

    def _html_table(self, t: _Table) -> str:
        frame, note = t.shown()
        body = self._fmt(frame, t.float_format).to_html(index=False, escape=True, border=0)
        cap = f"<p><i>{html.escape(t.caption)}</i></p>" if t.caption else ""
        return f'{cap}{body}<p>{html.escape(note)}<a href="{t.name}.csv">{t.name}.csv</a></p>'

    def _md_table(self, t: _Table) -> str:
        shown, note = t.shown()
        frame = self._fmt(shown, t.float_format)
        head = "| " + " | ".join(map(str, frame.columns)) + " |"
        rule = "|" + "---|" * len(frame.columns)
        rows = ["| " + " | ".join(str(v).replace("|", "\\|") for v in r) + " |" for r in frame.to_numpy()]
        cap = f"*{t.caption}*\n\n" if t.caption else ""
        return cap + "\n".join([head, rule, *rows]) + f"\n\n{note}[{t.name}.csv]({t.name}.csv)"

    def write(self) -> Path:
        """Write everything; returns the path of report.html."""
        self.out.mkdir(parents=True, exist_ok=True)
        html_parts = [f"<h1>{html.escape(self.title)}</h1>"]
        md_parts = [f"# {self.title}"]
        for w in self.warnings:
            html_parts.append(f'<p class="warning"><b>Warning:</b> {html.escape(w)}</p>')
            md_parts.append(f"> **Warning:** {w}")
        if self.headline:
            cells = "".join(
                f"<div>{html.escape(k)}<b>{html.escape(v)}</b></div>" for k, v in self.headline.items()
            )
            html_parts.append(f'<div class="headline">{cells}</div>')
            md_parts.append("\n".join(f"- **{k}**: {v}" for k, v in self.headline.items()))
        nav = " ".join(f'<a href="#{_slug(s.title)}">{html.escape(s.title)}</a>' for s in self.sections)
        html_parts.append(f"<nav>{nav}</nav>")
        for sec in self.sections:
            html_parts.append(f'<h2 id="{_slug(sec.title)}">{html.escape(sec.title)}</h2>')
            md_parts.append(f"## {sec.title}")
            for item in sec.items:
                if isinstance(item, _Table):
                    with atomic_open(self.out / f"{item.name}.csv", "w") as fh:
                        item.frame.to_csv(fh, index=False)
                    html_parts.append(self._html_table(item))
                    md_parts.append(self._md_table(item))
                elif isinstance(item, _Figure):
                    data = base64.b64encode(item.path.read_bytes()).decode("ascii")
                    cap = html.escape(item.caption)
                    html_parts.append(
                        f'<figure><img alt="{cap}" src="data:image/png;base64,{data}">'
                        f"<figcaption>{cap}</figcaption></figure>"
                    )
                    md_parts.append(f"![{item.caption}]({item.path.name})")
                else:
                    html_parts.append(f"<p>{html.escape(item)}</p>")
                    md_parts.append(item)
        page = (
            f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(self.title)}"
            f"</title><style>{_CSS}</style></head><body>{''.join(html_parts)}</body></html>\n"
        )
        atomic_write_text(self.out / "report.md", "\n\n".join(md_parts) + "\n")
        path = self.out / "report.html"
        atomic_write_text(path, page)
        return path
