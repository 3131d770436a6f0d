"""The main window: 3D viewer on the left, the pipeline tabs on the right.

File menu (new, open, save, save as, recent, quit with an unsaved-work prompt), Edit menu with
undo/redo wired to a ``QUndoStack``, a View menu mirroring the viewer's toolbar, a status bar and
the tabs Remesh, Track, Face Space, Viseme Space and Animate.

The window follows the project document: it subscribes to ``project.changed`` and redraws from
the model (napari style); edits go through undoable commands only.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from PySide6.QtCore import QEvent, QSettings, Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence, QUndoStack
from PySide6.QtWidgets import (
    QApplication,
    QFileDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QScrollArea,
    QSizePolicy,
    QSplitter,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from app import __version__
from app.errors import UserError
from app.io.project.document import Project, find_recovery, list_autosaves
from app.io.project.template_ref import (
    BUILTIN,
    TEMPLATE_KEY,
    resolve_template,
    stored_template,
    template_value,
)
from app.io.template_io import load_builtin_template, load_template
from app.model.common.commands import SetValue
from app.model.head.template import Template
from app.views.project_dialogs import (
    TEMPLATE_FILTER,
    OpenProjectDialog,
    last_dir,
    remember_dir,
)
from app.views.undo import push
from app.views.viewer import HeadViewer

#: Tabs in pipeline order, with the one line shown while a stage is not built yet.
TAB_TITLES = ("Remesh", "Track", "Face Space", "Viseme Space", "Animate")
_NOT_BUILT = {
    "Remesh": "Not built yet: fitting the template to a 3D scan (SPEC step 2) comes with the "
              "Remesh stage.",
    "Track": "Not built yet: tracking painted dots through recordings (SPEC step 4) comes with "
             "the Track stage.",
    "Face Space": "Not built yet: designing faces with PCA sliders (SPEC step 3) comes with the "
                  "Face Space stage.",
    "Viseme Space": "Not built yet: learning the 16-component ICA Viseme Space (SPEC step 5) "
                    "comes with the Viseme Space stage.",
    "Animate": "Not built yet: the timeline editor for visemes and emotions (SPEC steps 8-9) "
               "comes with the Animate stage.",
}
AUTOSAVE_INTERVAL_MS = 120_000
MAX_RECENT = 8
PROJECT_SUFFIX = ".vsproj"
#: the tabs' share of the window width at first (the viewer takes the rest and all growth), and
#: the width they never go below: room for a panel of labelled sliders
TABS_SHARE = 0.32
TABS_MIN_WIDTH = 330


def _not_built_tab(title: str) -> QWidget:
    w = QWidget()
    lay = QVBoxLayout(w)
    label = QLabel(_NOT_BUILT[title])
    label.setWordWrap(True)
    label.setObjectName("notBuiltLabel")
    lay.addWidget(label)
    lay.addStretch(1)
    return w


class MainWindow(QMainWindow):
    """Viseme Studio's main window.

    ``template`` replaces the built-in generic head (what a project naming no template, or
    "Use Built-in Template", shows); to start with a template file use
    :meth:`start_with_template`. Dialogs that ask the user go through :meth:`ask_save_changes`,
    :meth:`ask_open_path`, :meth:`ask_save_path` and :meth:`show_error` so tests can answer them.

    Layout: the viewer and the tabs share a splitter; the tabs start at ``TABS_SHARE`` of the
    width (never under ``TABS_MIN_WIDTH`` px, nor narrower than their titles), the viewer takes the rest and every extra pixel
    when the window grows; the split is remembered between sessions.
    """

    def __init__(self, template: Template | None = None, *, settings: QSettings | None = None):
        super().__init__()
        self.settings = settings or QSettings("Viseme Studio", "viseme-studio")
        self.undo_stack = QUndoStack(self)
        self.project: Project = Project.new("untitled")
        self._builtin_override = template
        self._template_cache: dict[str, Template] = {}

        self.viewer = HeadViewer(self)
        self.tabs = QTabWidget()
        self.tabs.setObjectName("pipelineTabs")
        self.tab_pages: dict[str, QWidget] = {}
        from app.views.animate_tab import AnimateTab
        from app.views.face_space_tab import FaceSpaceTab
        from app.views.remesh_tab import RemeshTab
        from app.views.track_tab import TrackTab
        from app.views.viseme_space_tab import VisemeSpaceTab

        stage_tabs = {"Remesh": RemeshTab, "Track": TrackTab, "Face Space": FaceSpaceTab,
                      "Viseme Space": VisemeSpaceTab, "Animate": AnimateTab}
        for title in TAB_TITLES:
            page = stage_tabs[title](self) if title in stage_tabs else _not_built_tab(title)
            self.tab_pages[title] = page
            self.tabs.addTab(page, title)
        # compact tab titles, so that all five fit in a third of a 1024 px window
        self.tabs.tabBar().setStyleSheet(
            "QTabBar::tab { padding: 4px 8px; margin-right: 1px; border: 1px solid palette(mid);"
            " border-bottom: none; border-top-left-radius: 3px; border-top-right-radius: 3px;"
            " background: palette(button); }"
            " QTabBar::tab:selected { background: palette(base); }")
        # wide enough for a slider panel and for every tab title (no scroll arrows hiding a tab)
        self.tabs.setMinimumWidth(self._tabs_min_width())
        self.tabs.setSizePolicy(QSizePolicy.Preferred, QSizePolicy.Expanding)
        self.viewer.setMinimumWidth(480)

        splitter = QSplitter(Qt.Horizontal)
        splitter.setObjectName("mainSplitter")
        splitter.addWidget(self.viewer)
        splitter.addWidget(self.tabs)
        splitter.setCollapsible(0, False)
        splitter.setCollapsible(1, False)
        splitter.setStretchFactor(0, 1)  # the viewer takes the growth
        splitter.setStretchFactor(1, 0)
        splitter.setHandleWidth(6)
        splitter.handle(1).setToolTip("Drag to share the width between the view and the tabs")
        self.splitter = splitter
        self.setCentralWidget(splitter)
        self._split_restored = False
        self._user_split = False  # True once the user drags the splitter (or it was restored)
        splitter.splitterMoved.connect(self._on_splitter_moved)
        self.tabs.currentChanged.connect(self._on_tab_change)
        self._rewriting_template = False
        # the shared 3D view shows the current tab's scene: see show_scene()
        self._scene_page: QWidget | None = None
        self._cameras: dict[int, object] = {}

        self._template_label = QLabel()
        self.statusBar().addPermanentWidget(self._template_label)
        self._build_menus()

        self.undo_stack.cleanChanged.connect(self._update_title)
        self.undo_stack.indexChanged.connect(self._update_title)
        self._autosave_timer = QTimer(self)
        self._autosave_timer.setInterval(AUTOSAVE_INTERVAL_MS)
        self._autosave_timer.timeout.connect(self.autosave)
        self._autosave_timer.start()

        self._attach_project(self.project)
        self.show_scene()
        self._watch_tab_contents()
        self.setMinimumSize(840, 600)  # viewer 480 + tabs 330 + handle; all shown from 1024 x 700
        self.resize(1280, 800)
        self._apply_default_split()
        state = self.settings.value("window/splitter")
        if state is not None:
            self._split_restored = self._user_split = bool(splitter.restoreState(state))

    def _tabs_min_width(self) -> int:
        """Room for the tab titles and for what the current tab needs (a page in a scroll area:
        its content's minimum width, so it needs no sideways scrolling)."""
        need = max(TABS_MIN_WIDTH, self.tabs.tabBar().sizeHint().width() + 8)
        page = self.tabs.currentWidget()
        if page is not None:
            # the page's own scroll area (a direct child), not one of its lists
            area = page if isinstance(page, QScrollArea) else page.findChild(
                QScrollArea, "", Qt.FindDirectChildrenOnly)
            if area is not None and area.widget() is not None:
                inner = area.widget().minimumSizeHint().width()
                extra = area.verticalScrollBar().sizeHint().width() + 2 * area.frameWidth()
                outer = page.width() - area.width() if area is not page else 0
                need = max(need, inner + extra + max(0, outer) + 8)
            else:
                need = max(need, page.minimumSizeHint().width() + 8)
        return need

    def _on_tab_change(self, *_args) -> None:
        """The view shows the new tab's scene; a tab that needs more width than the tabs have
        gets it (from the viewer)."""
        self.show_scene()
        self._fit_tabs()

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 - Qt API
        """A tab's content asked for a new layout (a longer label, more rows): the tabs get
        the width it needs now, not at the next tab change."""
        if event.type() == QEvent.LayoutRequest and obj in getattr(self, "_watched_contents", ()):
            self._fit_timer.start()
        return super().eventFilter(obj, event)

    def _watch_tab_contents(self) -> None:
        self._watched_contents = set()
        for page in self.tab_pages.values():
            area = page if isinstance(page, QScrollArea) else page.findChild(
                QScrollArea, "", Qt.FindDirectChildrenOnly)
            content = area.widget() if area is not None else page
            if content is not None:
                content.installEventFilter(self)
                self._watched_contents.add(content)
        self._fit_timer = QTimer(self)
        self._fit_timer.setSingleShot(True)
        self._fit_timer.setInterval(0)
        self._fit_timer.timeout.connect(self._fit_tabs)

    def _fit_tabs(self) -> None:
        """The tabs at least as wide as the current tab needs (taken from the viewer)."""
        need = self._tabs_min_width()
        if need == self.tabs.minimumWidth() and self.splitter.sizes()[-1] >= need:
            return
        self.tabs.setMinimumWidth(need)
        sizes = self.splitter.sizes()
        if len(sizes) == 2 and (sizes[1] < need or not self._user_split):
            if self._user_split:
                total = sum(sizes)
                self.splitter.setSizes([max(1, total - need), need])
            else:
                self._apply_default_split(self.centralWidget().width() or self.width())

    def _on_splitter_moved(self, *_args) -> None:
        self._user_split = True

    def _apply_default_split(self, width: int | None = None) -> None:
        w = width or self.width()
        tabs = max(self._tabs_min_width(), int(round(w * TABS_SHARE)))
        self.splitter.setSizes([max(1, w - tabs), tabs])

    def showEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().showEvent(event)
        if not self._split_restored:  # the real width is known now
            self._apply_default_split(self.centralWidget().width() or self.width())
            self._split_restored = True

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().resizeEvent(event)
        if not self._user_split:  # keep the default proportions until the user drags
            self._apply_default_split(self.centralWidget().width() or self.width())

    # ------------------------------------------------------------------ the shared 3D view
    def owns_view(self, page: QWidget) -> bool:
        """Whether ``page`` (a tab) is the one the 3D view shows: a tab draws into the view only
        then, and shows its scene again in :meth:`enter_view` when it becomes current."""
        return self.tabs.currentWidget() is page

    def show_scene(self, *, force: bool = False) -> None:
        """Show the current tab's scene in the 3D view. The tab left behind takes its own
        objects out (``leave_view``) and keeps its camera; the view is reset to the project's
        template at rest (no deformation, heat map or hidden skin left over), then the new tab
        draws what it has (``enter_view``) and gets its camera back."""
        page = self.tabs.currentWidget()
        old = self._scene_page
        if page is old and not force:
            return
        plotter = self.viewer.plotter
        if old is not None:
            if hasattr(old, "leave_view"):
                old.leave_view()
            self._cameras[id(old)] = plotter.camera_position
        self._scene_page = page
        self._show_project_template()
        if page is not None and hasattr(page, "enter_view"):
            page.enter_view()
        camera = self._cameras.get(id(page))
        if camera is not None and not force:
            plotter.camera_position = camera
        self.viewer.request_render()

    def _show_project_template(self) -> None:
        template = self.project_template()
        self.viewer.set_template(template)
        self.viewer.set_skin(None)

    def project_template(self) -> Template:
        """The template the project works on (the built-in head when its file cannot be read:
        the error is shown once, by :meth:`_refresh_template`)."""
        try:
            return self._load_template(self.current_template_path())
        except UserError:
            return self._load_template(BUILTIN)

    # ------------------------------------------------------------------ menus
    def _action(self, text: str, slot, shortcut=None, tip: str = "") -> QAction:
        act = QAction(text, self)
        if shortcut is not None:
            act.setShortcut(QKeySequence(shortcut))
        if tip:
            act.setStatusTip(tip)
            act.setToolTip(tip)
        act.triggered.connect(slot)
        return act

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file_menu = bar.addMenu("&File")
        self.act_new = self._action("&New Project", self.new_project, QKeySequence.New,
                                    "Start a new, empty project")
        self.act_open = self._action("&Open Project...", self.open_project_dialog,
                                     QKeySequence.Open, "Open a .vsproj project folder")
        self.recent_menu = file_menu.addMenu("Open &Recent")
        self.act_save = self._action("&Save", self.save, QKeySequence.Save,
                                     "Save the project (atomic: a crash never breaks the file)")
        self.act_save_as = self._action("Save &As...", self.save_as, QKeySequence.SaveAs,
                                        "Save the project under a new name")
        self.act_import_template = self._action(
            "Use &Template...", self.use_template_dialog, "Ctrl+T",
            "Show another head template (Viseme Studio .npz or ICT Face Model .npz); undoable")
        self.act_builtin_template = self._action(
            "Use &Built-in Template", lambda: self.set_template_path("builtin"), None,
            "Go back to the built-in generic head template; undoable")
        self.act_quit = self._action("&Quit", self.close, QKeySequence.Quit, "Quit Viseme Studio")
        file_menu.insertAction(self.recent_menu.menuAction(), self.act_new)
        file_menu.insertAction(self.recent_menu.menuAction(), self.act_open)
        for act in (self.act_save, self.act_save_as):
            file_menu.addAction(act)
        file_menu.addSeparator()
        file_menu.addAction(self.act_import_template)
        file_menu.addAction(self.act_builtin_template)
        file_menu.addSeparator()
        file_menu.addAction(self.act_quit)
        self._rebuild_recent_menu()

        edit_menu = bar.addMenu("&Edit")
        self.act_undo = self.undo_stack.createUndoAction(self, "&Undo")
        self.act_undo.setShortcut(QKeySequence.Undo)
        self.act_redo = self.undo_stack.createRedoAction(self, "&Redo")
        self.act_redo.setShortcuts(_redo_shortcuts())
        edit_menu.addAction(self.act_undo)
        edit_menu.addAction(self.act_redo)

        view_menu = bar.addMenu("&View")
        for act in self.viewer.view_actions():
            view_menu.addAction(act)
        view_menu.addMenu(self.viewer.parts_menu)

        help_menu = bar.addMenu("&Help")
        self.act_guide = self._action("&User Guide", self.show_user_guide, QKeySequence.HelpContents,
                                      "The user guide: the README and the documentation pages")
        help_menu.addAction(self.act_guide)
        help_menu.addAction(self._action("&About Viseme Studio", self._about))

    def show_user_guide(self):
        """Help > User Guide (F1): the documentation pages, rendered; returns the window."""
        from app.views.user_guide import UserGuide

        if getattr(self, "_guide", None) is None:
            self._guide = UserGuide(self)
        self._guide.show()
        self._guide.raise_()
        return self._guide

    def _about(self) -> None:
        QMessageBox.about(self, "About Viseme Studio",
                          f"Viseme Studio {__version__}\nRealistic 3D speech animation of faces.")

    # ------------------------------------------------------------------ project
    def _attach_project(self, project: Project) -> None:
        old = getattr(self, "_attached", None)
        if old is not None:
            try:
                old.changed.disconnect(self._on_project_change)
                old.changed.disconnect(self._forward_project_change)
                old.dirty_changed.disconnect(self._update_title)
            except (TypeError, ValueError, RuntimeError):
                pass
        self.project = project
        self._attached = project
        project.changed.connect(self._on_project_change)
        project.changed.connect(self._forward_project_change)
        project.dirty_changed.connect(self._update_title)
        self.undo_stack.clear()
        self.undo_stack.setClean()
        for page in self.tab_pages.values():
            if hasattr(page, "attach_project"):
                page.attach_project(project)
        self._on_project_change()

    def _on_project_change(self, key: str | None = None) -> None:
        if self._rewriting_template:
            return
        if key is None or key == TEMPLATE_KEY:   # other keys belong to the tabs
            self._refresh_template()
        self._update_title()

    def _forward_project_change(self, key: str = "") -> None:
        """Pass a change of the project's ``key`` to every tab that has ``on_project_change``."""
        for page in self.tab_pages.values():
            handler = getattr(page, "on_project_change", None)
            if handler is not None:
                handler(key)

    def is_modified(self) -> bool:
        return bool(self.project.dirty) or not self.undo_stack.isClean()

    def _update_title(self, *args) -> None:
        name = self.project.name or "untitled"
        self.setWindowTitle(f"{name}[*] — Viseme Studio")
        self.setWindowModified(self.is_modified())

    def new_project(self) -> bool:
        if not self.maybe_save():
            return False
        self._attach_project(Project.new("untitled"))
        self.statusBar().showMessage("New project", 3000)
        return True

    def open_project_dialog(self) -> bool:
        path = self.ask_open_path()
        if not path:
            return False
        return self.open_project(Path(path))

    def open_project(self, path: Path, *, check_recovery: bool = True) -> bool:
        """Open ``path``; on error show it and keep the current project untouched."""
        if not self.maybe_save():
            return False
        path = Path(path)
        try:
            recovery = find_recovery(path) if check_recovery and path.exists() else None
            if recovery is not None and self.ask_recover(path, recovery):
                project = Project.recover(path)
            else:
                project = Project.load(path)
        except UserError as err:
            self.show_error("Cannot open project", str(err))
            return False
        self._attach_project(project)
        self._add_recent(project.path or path)
        remember_dir(self.settings, "project", project.path or path)
        self.statusBar().showMessage(f"Opened {path}", 5000)
        return True

    def offer_startup_recovery(self) -> bool:
        """After a crash: offer the newest autosave of a never-saved project. True if recovered."""
        autosaves = list_autosaves()
        if not autosaves or not self.ask_recover(Path("untitled project"), autosaves[0]):
            return False
        try:
            project = Project.recover(autosaves[0])
        except UserError as err:
            self.show_error("Cannot recover", str(err))
            return False
        self._attach_project(project)
        self.statusBar().showMessage(f"Recovered unsaved work from {autosaves[0]}", 8000)
        return True

    def save(self) -> bool:
        if self.project.path is None:
            return self.save_as()
        return self._save_to(None)

    def save_as(self) -> bool:
        path = self.ask_save_path()
        if not path:
            return False
        path = Path(path)
        if path.suffix != PROJECT_SUFFIX:
            path = path.with_name(path.name + PROJECT_SUFFIX)
        return self._save_to(path)

    def _save_to(self, path: Path | None) -> bool:
        before = template_value(self.project)
        refs_before: dict[str, object] = {}
        if path is not None:
            self._store_template_relative_to(path)
            refs_before = self._store_file_refs_relative_to(path)
        try:
            self.project.save(path)
        except (UserError, OSError) as err:
            self._set_template_value_quietly(before)
            for key, value in refs_before.items():
                self.set_value_quietly(key, value)
            self.show_error("Cannot save project", str(err))
            return False
        self.undo_stack.setClean()
        self._add_recent(self.project.path)
        remember_dir(self.settings, "project", self.project.path)
        self._update_title()
        self.statusBar().showMessage(f"Saved {self.project.path}", 5000)
        return True

    def _store_template_relative_to(self, target: Path) -> None:
        """Before saving to a new folder: the template path relative to it (the same file)."""
        from app.io.project.document import with_suffix

        value = template_value(self.project)
        self._set_template_value_quietly(
            stored_template(value, self.project.path, with_suffix(target)))

    def _store_file_refs_relative_to(self, target: Path) -> dict[str, object]:
        """Before saving to a new folder: the tabs' file references (a take, a scan) relative
        to it. Returns the values before, to put back if the save fails."""
        from app.io.project.document import with_suffix
        from app.io.project.file_refs import check_ref, rebase_ref

        before = {}
        for page in self.tab_pages.values():
            for key in getattr(page, "FILE_REF_KEYS", ()):
                ref = self.project.get_value(key)
                if ref is None or check_ref(ref) is not None:
                    continue
                before[key] = ref
                self.set_value_quietly(key, {**ref, **rebase_ref(ref, self.project.path,
                                                                 with_suffix(target))})
        return before

    def set_value_quietly(self, key: str, value) -> None:
        """Store the same thing under another spelling (a path made relative): not an undo
        step and no unsaved-work mark of its own."""
        if value == self.project.get_value(key):
            return
        was_dirty = self.project.dirty
        self.project.set_value(key, value)
        if not was_dirty:
            self.project.set_dirty(False)

    def _set_template_value_quietly(self, value: str) -> None:
        """Store the same template under another spelling: no redraw, no unsaved-work mark."""
        if value == template_value(self.project):
            return
        was_dirty = self.project.dirty
        self._rewriting_template = True
        try:
            self.project.set_value(TEMPLATE_KEY, value)
        finally:
            self._rewriting_template = False
        if not was_dirty:
            self.project.set_dirty(False)

    def autosave(self) -> None:
        """Write a recovery copy if there is unsaved work (never touches the real project)."""
        if not self.is_modified():
            return
        try:
            self.project.autosave()
        except (UserError, OSError) as err:
            self.statusBar().showMessage(f"Autosave failed: {err}", 10000)

    def maybe_save(self) -> bool:
        """Ask about unsaved work. Returns False if the user cancelled."""
        if not self.is_modified():
            return True
        answer = self.ask_save_changes()
        if answer == QMessageBox.Save:
            return self.save()
        if answer == QMessageBox.Discard:
            self.project.discard_autosave()  # the user threw this work away on purpose
            return True
        return False

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        if self.maybe_save():
            self._autosave_timer.stop()
            self.settings.setValue("window/splitter", self.splitter.saveState())
            event.accept()
            self.viewer.close()  # release its GL resources while the context is alive
        else:
            event.ignore()

    # ------------------------------------------------------------------ recent files
    def recent_paths(self) -> list[str]:
        value = self.settings.value("recent", [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])]

    def _add_recent(self, path: Path | None) -> None:
        if path is None:
            return
        items = [str(Path(path))] + [p for p in self.recent_paths() if p != str(Path(path))]
        self.settings.setValue("recent", items[:MAX_RECENT])
        self._rebuild_recent_menu()

    def _rebuild_recent_menu(self) -> None:
        self.recent_menu.clear()
        paths = self.recent_paths()
        if not paths:
            act = self.recent_menu.addAction("(no recent projects)")
            act.setEnabled(False)
            return
        for i, p in enumerate(paths):
            act = self.recent_menu.addAction(f"&{i + 1} {p}")
            act.triggered.connect(lambda _checked=False, p=p: self.open_project(Path(p)))

    # ------------------------------------------------------------------ template
    def current_template_path(self) -> str:
        """"builtin" or the absolute path of the template file the project uses."""
        return resolve_template(template_value(self.project), self.project.path)

    def _stored_value(self, path: str) -> str:
        """How the project stores ``path``: relative to its folder once it has one."""
        if path == BUILTIN or self.project.path is None:
            return path
        return stored_template(path, None, self.project.path)

    def set_template_path(self, path: str) -> bool:
        """Undoably make the project show the template at ``path`` ("builtin" for the built-in)."""
        if path != BUILTIN:
            path = resolve_template(str(path), None)
            try:
                self._load_template(path)
            except UserError as err:
                self.show_error("Cannot use template", str(err))
                return False
        if path == self.current_template_path():
            return True
        label = "built-in template" if path == BUILTIN else Path(path).name
        push(self.undo_stack, SetValue(self.project, TEMPLATE_KEY, self._stored_value(path),
                                       text=f"Use {label}"))
        return True

    def start_with_template(self, path: str | Path) -> bool:
        """Make the (new, unsaved) project use the template file ``path`` from the start: not an
        undo step and not unsaved work; it is saved with the project."""
        path = resolve_template(str(path), None)
        try:
            self._load_template(path)
        except UserError as err:
            self.show_error("Cannot use template", str(err))
            return False
        was_dirty = self.project.dirty
        self.project.set_value(TEMPLATE_KEY, self._stored_value(path))
        if not was_dirty:
            self.project.set_dirty(False)
        self._update_title()
        return True

    def use_template_dialog(self) -> bool:
        path = self.ask_template_path()
        if not path:
            return False
        remember_dir(self.settings, "template", path)
        return self.set_template_path(path)

    def _load_template(self, key: str) -> Template:
        if key in self._template_cache:
            return self._template_cache[key]
        if key == BUILTIN:
            t = self._builtin_override or load_builtin_template()
        else:
            t = _load_any_template(Path(key))
        self._template_cache[key] = t
        return t

    def _refresh_template(self) -> None:
        key = self.current_template_path()
        try:
            template = self._load_template(key)
        except UserError as err:
            self.show_error("Cannot show template", str(err))
            template = self._load_template(BUILTIN)
        if self._scene_page is None or not hasattr(self._scene_page, "enter_view"):
            if self.viewer.template is not template:
                self.viewer.set_template(template)
        else:                    # the tab's scene is drawn on the project's template: again
            self.show_scene(force=True)
        n_parts = len(template.parts)
        self._template_label.setText(
            f"{template.name}: {template.n_vertices} skin vertices, {n_parts} parts, "
            f"{len(template.feature_points)} feature points ({template.units})")

    # ------------------------------------------------------------------ dialogs (tests answer these)
    def ask_save_changes(self):
        return QMessageBox.question(
            self, "Unsaved changes",
            f"Save the changes to '{self.project.name}' before closing it?",
            QMessageBox.Save | QMessageBox.Discard | QMessageBox.Cancel, QMessageBox.Save)

    def ask_recover(self, path: Path, recovery: Path) -> bool:
        answer = QMessageBox.question(
            self, "Recover unsaved work",
            f"'{path}' has autosaved work newer than its last save (in {recovery}).\n"
            "Recover the autosaved work?", QMessageBox.Yes | QMessageBox.No, QMessageBox.Yes)
        return answer == QMessageBox.Yes

    def make_open_dialog(self) -> OpenProjectDialog:
        """The Open Project dialog: recent projects and a browser starting in the last folder."""
        return OpenProjectDialog(self, self.recent_paths(), last_dir(self.settings, "project"))

    def ask_open_path(self) -> str:
        dlg = self.make_open_dialog()
        return dlg.chosen if dlg.exec() else ""

    def make_save_dialog(self) -> QFileDialog:
        """Save As, starting in the last project folder with the project's name filled in."""
        dlg = QFileDialog(self, "Save project as", last_dir(self.settings, "project"),
                          "Viseme Studio project (*.vsproj)")
        dlg.setAcceptMode(QFileDialog.AcceptSave)
        dlg.setOption(QFileDialog.DontUseNativeDialog, True)
        dlg.setDefaultSuffix(PROJECT_SUFFIX.lstrip("."))
        dlg.selectFile(f"{self.project.name}{PROJECT_SUFFIX}")
        return dlg

    def ask_save_path(self) -> str:
        dlg = self.make_save_dialog()
        return dlg.selectedFiles()[0] if dlg.exec() and dlg.selectedFiles() else ""

    def ask_template_path(self) -> str:
        path, _ = QFileDialog.getOpenFileName(self, "Use template",
                                              last_dir(self.settings, "template"),
                                              TEMPLATE_FILTER)
        return path

    def show_error(self, title: str, message: str) -> None:
        self.statusBar().showMessage(message, 10000)
        QMessageBox.critical(self, title, message)


def _redo_shortcuts() -> list[QKeySequence]:
    """The platform's Redo keys plus Ctrl+Shift+Z and Ctrl+Y, each once (a sequence listed twice
    makes Qt report an ambiguous shortcut and do nothing)."""
    keys: list[QKeySequence] = []
    for k in [*QKeySequence.keyBindings(QKeySequence.Redo), QKeySequence("Ctrl+Shift+Z"),
              QKeySequence("Ctrl+Y")]:
        if not k.isEmpty() and all(k != other for other in keys):
            keys.append(k)
    return keys


def _load_any_template(path: Path) -> Template:
    """A Viseme Studio template file, or the ICT Face Model (recognised by its arrays)."""
    if not path.exists():
        raise UserError(f"{path}: no such file")
    try:
        return load_template(path)
    except UserError as first:
        try:
            from app.io.ict import is_ict_file, load_ict_template
        except ImportError:
            raise first from None
        if is_ict_file(path):
            return load_ict_template(path)
        raise


def run_gui(project: Path | None = None, template: Path | None = None) -> int:
    """Open the main window (the ``viseme-studio`` command without arguments)."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") \
            and not os.environ.get("WAYLAND_DISPLAY") \
            and os.environ.get("QT_QPA_PLATFORM", "") not in ("offscreen", "minimal"):
        raise UserError("no display: run the GUI on a desktop, or headless under "
                        "xvfb-run -a -s '-screen 0 1280x1024x24' viseme-studio")
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("Viseme Studio")
    if template:
        _load_any_template(Path(template))  # a bad file stops here with a clear message
    win = MainWindow()
    win.show()
    if project:
        win.open_project(Path(project))
    elif not win.offer_startup_recovery() and template:
        win.start_with_template(template)
    return app.exec()
