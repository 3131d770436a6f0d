"""Help > User Guide: the repository's own pages (README and ``docs/*.md``) rendered in a window.

The pages are read from the checkout (or the installed package's source tree) at run time, so
the guide is what the documentation says now; links between the pages and their pictures work
(a page's folder is on the browser's search path). Nothing is fetched from the network.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QUrl
from PySide6.QtGui import QTextDocument
from PySide6.QtWidgets import (
    QDialog,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QSplitter,
    QTextBrowser,
    QVBoxLayout,
)

REPO = Path(__file__).resolve().parents[2]


def guide_pages(root: Path = REPO) -> list[tuple[str, Path]]:
    """(title, path) of the guide's pages: the README first, then ``docs/*.md`` by name; the
    title is each page's first heading."""
    pages = []
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        if not path.is_file():
            continue
        title = path.stem
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("# "):
                title = line[2:].strip()
                break
        pages.append((title, path))
    return pages


class UserGuide(QDialog):
    """The guide: the list of pages on the left, the page on the right (links followed)."""

    def __init__(self, parent=None, root: Path = REPO):
        super().__init__(parent)
        self.setWindowTitle("Viseme Studio — User Guide")
        self.resize(980, 720)
        self.pages = guide_pages(root)
        self.list = QListWidget()
        self.list.setToolTip("The pages of the guide: the README and the documentation folder")
        self.browser = QTextBrowser()
        self.browser.setOpenLinks(True)
        self.browser.setOpenExternalLinks(True)
        self.browser.setSearchPaths([str(root), str(root / "docs")])
        self.browser.setToolTip("")
        for title, _ in self.pages:
            self.list.addItem(title)
        self.list.currentRowChanged.connect(self.show_page)
        split = QSplitter()
        split.addWidget(self.list)
        split.addWidget(self.browser)
        split.setStretchFactor(1, 1)
        split.setSizes([230, 750])
        lay = QVBoxLayout(self)
        if not self.pages:
            lay.addWidget(QLabel(f"No documentation found in {root} (README.md, docs/)."))
        row = QHBoxLayout()
        row.addWidget(split)
        lay.addLayout(row)
        if self.pages:
            self.list.setCurrentRow(0)

    def show_page(self, row: int) -> None:
        if 0 <= row < len(self.pages):
            path = self.pages[row][1]
            self.browser.setSource(QUrl.fromLocalFile(str(path)),
                                   QTextDocument.MarkdownResource)
