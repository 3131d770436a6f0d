"""File dialogs of the main window: open a project (recent projects plus a folder browser that
shows only what leads to ``.vsproj`` folders), save a project, pick a template.

Every dialog starts in the folder used last for its kind of file (kept in ``QSettings`` under
``last_dir/<kind>``), not in the process's current directory.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings, Qt
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

PROJECT_SUFFIX = ".vsproj"
PROJECT_FILTER = "Viseme Studio projects (*.vsproj project.json)"
TEMPLATE_FILTER = "Head templates (*.npz);;All files (*)"


def last_dir(settings: QSettings, kind: str) -> str:
    """The folder a ``kind`` dialog ("project", "template") last used, or the home folder."""
    value = settings.value(f"last_dir/{kind}", "")
    if value and Path(str(value)).is_dir():
        return str(value)
    return str(Path.home())


def remember_dir(settings: QSettings, kind: str, path: str | Path) -> None:
    """Remember the folder of ``path`` (a file or a project folder) for the next ``kind`` dialog."""
    p = Path(path)
    folder = p.parent if (p.suffix or p.is_file() or p.name.endswith(PROJECT_SUFFIX)) else p
    settings.setValue(f"last_dir/{kind}", str(folder))


def project_browser(parent: QWidget | None, start: str) -> QFileDialog:
    """A folder browser for projects: lists folders and ``project.json`` files only; entering (or
    choosing) a ``name.vsproj`` folder opens it at once."""
    dlg = QFileDialog(parent, "Open project", start, PROJECT_FILTER)
    dlg.setOption(QFileDialog.DontUseNativeDialog, True)
    dlg.setFileMode(QFileDialog.ExistingFile)
    dlg.setAcceptMode(QFileDialog.AcceptOpen)
    dlg.setLabelText(QFileDialog.FileName, "Project:")
    dlg.chosen_project = ""

    def _entered(folder: str) -> None:
        if folder.endswith(PROJECT_SUFFIX):
            dlg.chosen_project = folder
            # done(), not accept(): QFileDialog.accept() would only step into the folder
            dlg.done(QDialog.Accepted)

    dlg.directoryEntered.connect(_entered)
    return dlg


def browser_result(dlg: QFileDialog) -> str:
    """The project folder an accepted :func:`project_browser` dialog chose ('' if none)."""
    if dlg.chosen_project:
        return dlg.chosen_project
    files = dlg.selectedFiles()
    if not files:
        return ""
    p = Path(files[0])
    return str(p.parent if p.name == "project.json" else p)


class OpenProjectDialog(QDialog):
    """Open Project: the recent projects (double-click opens one) and a Browse button.

    After ``exec()``, :attr:`chosen` is the project folder to open ('' when cancelled).
    """

    def __init__(self, parent: QWidget | None, recent: list[str], start_dir: str):
        super().__init__(parent)
        self.setWindowTitle("Open Project")
        self.start_dir = start_dir
        self.chosen = ""
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel("Recent projects:"))
        self.recent_list = QListWidget()
        self.recent_list.setObjectName("recentProjects")
        for p in recent:
            path = Path(p)
            item = QListWidgetItem(f"{path.name.removesuffix(PROJECT_SUFFIX)}    {path.parent}")
            item.setData(Qt.UserRole, str(path))
            item.setToolTip(str(path))
            if not path.exists():
                item.setFlags(item.flags() & ~Qt.ItemIsEnabled)
                item.setText(item.text() + "    (missing)")
            self.recent_list.addItem(item)
        if not recent:
            item = QListWidgetItem("(no recent projects)")
            item.setFlags(Qt.NoItemFlags)
            self.recent_list.addItem(item)
        self.recent_list.itemActivated.connect(self._open_item)
        lay.addWidget(self.recent_list, 1)
        buttons = QDialogButtonBox(QDialogButtonBox.Open | QDialogButtonBox.Cancel)
        self.browse_button = QPushButton("&Browse...")
        self.browse_button.setToolTip(f"Find a project folder (name{PROJECT_SUFFIX}) on disk, "
                                      f"starting in {start_dir}")
        buttons.addButton(self.browse_button, QDialogButtonBox.ActionRole)
        self.browse_button.clicked.connect(self.browse)
        buttons.accepted.connect(self._open_selected)
        buttons.rejected.connect(self.reject)
        lay.addWidget(buttons)
        self.resize(560, 360)

    def _open_item(self, item: QListWidgetItem) -> None:
        path = item.data(Qt.UserRole)
        if path and item.flags() & Qt.ItemIsEnabled:
            self.chosen = str(path)
            self.accept()

    def _open_selected(self) -> None:
        item = self.recent_list.currentItem()
        if item is not None:
            self._open_item(item)
        else:
            self.browse()

    def make_browser(self) -> QFileDialog:
        return project_browser(self, self.start_dir)

    def browse(self) -> None:
        dlg = self.make_browser()
        if dlg.exec():
            chosen = browser_result(dlg)
            if chosen:
                self.chosen = chosen
                self.accept()
