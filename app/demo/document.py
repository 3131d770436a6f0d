"""One report, two renderings: a self-contained HTML page (pictures inline as base64 PNG or
SVG, the MP4 inline, no network) and its Markdown twin (pictures as files beside it)."""

from __future__ import annotations

import base64
import shutil
from html import escape
from pathlib import Path

CSS = """body{font-family:sans-serif;max-width:1080px;margin:2em auto;padding:0 1em;color:#222;
line-height:1.45}h1{font-size:1.7em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:2em}table{border-collapse:collapse;margin:.8em 0}td,th{border:1px solid #ccc;
padding:.25em .6em;text-align:left;font-size:.92em}th{background:#f2f2f2}td.n{text-align:right}img,svg,video{max-width:100%;height:auto;display:block;
margin:.6em 0}figcaption{font-size:.88em;color:#555;margin-bottom:1em}.note{color:#555;
font-size:.92em}.failed{color:#b00;font-weight:bold}code{background:#f4f4f4;padding:0 .2em}"""


class Report:
    """Blocks added in order, rendered by :meth:`html` and :meth:`markdown`."""

    def __init__(self, title: str):
        self.title = title
        self.blocks: list[tuple] = []

    def h2(self, text: str, anchor: str) -> None:
        self.blocks.append(("h2", text, anchor))

    def p(self, text: str, note: bool = False) -> None:
        """A paragraph; ``text`` may hold ``code`` in backticks."""
        self.blocks.append(("p", text, note))

    def table(self, headers: list[str], rows: list[list]) -> None:
        self.blocks.append(("table", headers, [[_cell(c) for c in r] for r in rows]))

    def image(self, path: Path | None, caption: str) -> None:
        """A PNG (skipped when ``path`` is None: the stage that draws it did not run)."""
        if path is not None:
            self.blocks.append(("img", Path(path), caption))

    def svg(self, text: str | None, name: str, caption: str) -> None:
        if text is not None:
            self.blocks.append(("svg", text, name, caption))

    def video(self, path: Path, caption: str) -> None:
        self.blocks.append(("video", Path(path), caption))

    # ------------------------------------------------------------------------- renderings
    def html(self) -> str:
        out = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
               f"<title>{escape(self.title)}</title><style>{CSS}</style></head><body>"
               f"<h1>{escape(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h2":
                out.append(f"<h2 id='{b[2]}'>{escape(b[1])}</h2>")
            elif kind == "p":
                out.append(f"<p{' class=note' if b[2] else ''}>{_inline_html(b[1])}</p>")
            elif kind == "table":
                out.append("<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in b[1])
                           + "</tr>" + "".join("<tr>" + "".join(
                               f"<td>{_inline_html(c)}</td>" for c in r) + "</tr>"
                               for r in b[2]) + "</table>")
            elif kind == "img":
                data = base64.b64encode(b[1].read_bytes()).decode()
                out.append(f"<figure><img alt='{escape(b[2])}' src='data:image/png;base64,"
                           f"{data}'><figcaption>{_inline_html(b[2])}</figcaption></figure>")
            elif kind == "svg":
                out.append(f"<figure>{b[1]}<figcaption>{_inline_html(b[3])}</figcaption>"
                           "</figure>")
            elif kind == "video":
                data = base64.b64encode(b[1].read_bytes()).decode()
                out.append(f"<figure><video controls preload='metadata' width='480' "
                           f"src='data:video/mp4;base64,{data}'></video><figcaption>"
                           f"{_inline_html(b[2])}</figcaption></figure>")
        out.append("</body></html>")
        return "\n".join(out)

    def markdown(self, files: Path, rel: str) -> str:
        """Markdown; pictures are copied into ``files`` and linked as ``rel/<name>``."""
        files.mkdir(parents=True, exist_ok=True)
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h2":
                out += [f"## {b[1]}", ""]
            elif kind == "p":
                out += [b[1], ""]
            elif kind == "table":
                out.append("| " + " | ".join(b[1]) + " |")
                out.append("|" + "|".join("---" for _ in b[1]) + "|")
                out += ["| " + " | ".join(c.replace("|", "/") for c in r) + " |" for r in b[2]]
                out.append("")
            elif kind in ("img", "video"):
                shutil.copyfile(b[1], files / b[1].name)
                link = f"{rel}/{b[1].name}"
                out += [f"![{b[2]}]({link})" if kind == "img" else f"[the video: {b[2]}]({link})",
                        ""]
            elif kind == "svg":
                (files / f"{b[2]}.svg").write_text(b[1], encoding="utf-8")
                out += [f"![{b[3]}]({rel}/{b[2]}.svg)", ""]
        return "\n".join(out)


def _cell(c) -> str:
    if isinstance(c, float):
        return f"{c:.2f}"
    return str(c)


def _inline_html(text: str) -> str:
    parts = str(text).split("`")
    return "".join(f"<code>{escape(p)}</code>" if k % 2 else escape(p)
                   for k, p in enumerate(parts))
