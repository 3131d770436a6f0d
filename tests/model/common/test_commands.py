"""Undo commands: push -> undo -> redo round-trips the project exactly; merging; clean state."""

from __future__ import annotations

import numpy as np
import pytest

from app.io.project.document import Project
from app.model.common.commands import (
    ABSENT,
    CallbackCommand,
    Command,
    CommandStack,
    DeleteKey,
    Macro,
    SetArray,
    SetValue,
)


def _copy(p: Project) -> Project:
    q = Project.new(p.name)
    values, arrays = p.snapshot()
    for k, v in values.items():
        q.set_value(k, v)
    for k, a in arrays.items():
        q.set_array(k, a)
    return q


def _random_command(p: Project, rng: np.random.Generator) -> Command:
    key = f"k{int(rng.integers(0, 6))}"
    r = rng.random()
    if r < 0.35:
        return SetValue(p, key, {"x": float(rng.normal()), "l": [int(rng.integers(9))]})
    if r < 0.7:
        return SetArray(p, key, rng.normal(size=(int(rng.integers(0, 4)), 3)).astype(
            rng.choice(["<f4", ">f8", "<f8"])))
    if r < 0.85:
        return DeleteKey(p, key)
    return Macro("two at once", [SetValue(p, key, "m"), SetArray(p, key + "b", np.arange(3))])


def test_push_undo_redo_round_trips_exactly(tmp_path):
    rng = np.random.default_rng(11)
    p = Project.new("undo")
    p.set_value("k0", "initial")
    p.set_array("k1", np.arange(4, dtype=np.int16))
    stack = CommandStack()
    states = [_copy(p)]
    for _ in range(60):
        stack.push(_random_command(p, rng))
        states.append(_copy(p))
    assert len(stack) == 60 and stack.index == 60
    for i in range(59, -1, -1):
        assert stack.undo()
        assert p.same_content(states[i]), f"undo to {i} differs"
    assert not stack.undo() and not stack.can_undo()
    for i in range(1, 61):
        assert stack.redo()
        assert p.same_content(states[i]), f"redo to {i} differs"
    assert not stack.redo()
    stack.set_index(17)
    assert p.same_content(states[17])
    # and the state reached by undo/redo saves and loads exactly
    stack.set_index(42)
    q = Project.load(p.save(tmp_path / "u"))
    assert q.same_content(states[42])


def test_do_and_undo_are_idempotent():
    p = Project.new("x")
    p.set_array("a", np.zeros(3))
    cmd = SetValue(p, "a", [1, 2])
    cmd.do()
    cmd.do()
    assert p.get_value("a") == [1, 2]
    cmd.undo()
    cmd.undo()
    assert p.kind("a") == "array" and p.get_array("a").tolist() == [0, 0, 0]
    d = DeleteKey(p, "a")
    d.do()
    d.do()
    assert "a" not in p
    d.undo()
    assert p.get_array("a").dtype == np.float64


def test_commands_keep_their_own_copies():
    p = Project.new("x")
    new = {"list": [1]}
    arr = np.ones(3)
    c1 = SetValue(p, "v", new)
    c2 = SetArray(p, "a", arr)
    new["list"].append(2)
    arr[:] = 7
    c1.do()
    c2.do()
    assert p.get_value("v") == {"list": [1]} and p.get_array("a").tolist() == [1, 1, 1]


def test_slider_drag_merges_into_one_step():
    p = Project.new("x")
    p.set_value("slider", 0.0)
    stack = CommandStack()
    for v in np.linspace(0.1, 1.0, 10):
        stack.push(SetValue(p, "slider", float(v), merge_id="drag:slider"))
    assert len(stack) == 1 and p.get_value("slider") == 1.0
    stack.push(SetValue(p, "other", 1, merge_id="drag:slider"))  # another key: no merge
    assert len(stack) == 2
    stack.undo()
    stack.undo()
    assert p.get_value("slider") == 0.0
    stack.redo()
    assert p.get_value("slider") == 1.0


def test_drag_back_to_the_start_leaves_no_step():
    p = Project.new("x")
    p.set_value("s", 5)
    stack = CommandStack()
    for v in (6, 7, 5):
        stack.push(SetValue(p, "s", v, merge_id="drag"))
    assert len(stack) == 0 and not stack.can_undo() and p.get_value("s") == 5


def test_live_preview_then_one_command_on_release():
    p = Project.new("x")
    p.set_array("shape", np.zeros(4))
    stack = CommandStack()
    pressed = p.get_array("shape")
    for t in (0.2, 0.5, 0.9):  # the slider previews live, outside the undo history
        p.set_array("shape", np.full(4, t))
    stack.push(SetArray(p, "shape", np.full(4, 0.9), old=pressed, text="Drag shape"))
    assert len(stack) == 1 and stack.undo_text() == "Drag shape"
    stack.undo()
    assert p.get_array("shape").tolist() == [0, 0, 0, 0]
    stack.redo()
    assert p.get_array("shape").tolist() == [0.9] * 4
    c = SetValue(p, "fresh", 3, old=ABSENT)
    c.do()
    c.undo()
    assert "fresh" not in p


def test_merge_never_reaches_into_the_saved_state_and_clean_tracking(tmp_path):
    p = Project.new("x")
    stack = CommandStack()
    stack.on_clean_changed.append(lambda clean: p.set_dirty(not clean))
    stack.push(SetValue(p, "s", 1, merge_id="m"))
    p.save(tmp_path / "x")
    stack.set_clean()
    assert stack.is_clean() and not p.dirty
    stack.push(SetValue(p, "s", 2, merge_id="m"))
    assert len(stack) == 2 and p.dirty  # not merged into the saved command
    stack.push(SetValue(p, "s", 3, merge_id="m"))
    assert len(stack) == 2  # merged into the unsaved one
    stack.undo()
    assert stack.is_clean() and not p.dirty and p.get_value("s") == 1
    stack.undo()
    assert p.dirty
    stack.push(SetValue(p, "t", 1))  # the saved state is now in the dropped redo tail
    assert stack.clean_index == -1 and not stack.is_clean()
    stack.clear()
    assert stack.is_clean() and len(stack) == 0


def test_macro_undoes_in_reverse_order():
    log = []
    p = Project.new("x")
    m = Macro("both", [CallbackCommand("a", lambda: log.append("do a"), lambda: log.append("undo a")),
                       SetValue(p, "k", 1),
                       CallbackCommand("b", lambda: log.append("do b"), lambda: log.append("undo b"))])
    stack = CommandStack()
    stack.push(m)
    stack.undo()
    assert log == ["do a", "do b", "undo b", "undo a"] and "k" not in p
    assert stack.redo_text() == "both"


def test_limit_and_texts():
    p = Project.new("x")
    stack = CommandStack(limit=3)
    changes = []
    stack.on_change.append(lambda: changes.append(stack.index))
    for i in range(5):
        stack.push(SetValue(p, "k", i, text=f"set {i}"))
    assert len(stack) == 3 and stack.undo_text() == "set 4" and stack.clean_index == -1
    while stack.undo():
        pass
    assert p.get_value("k") == 1 and stack.redo_text() == "set 2"
    assert changes == [1, 2, 3, 3, 3, 2, 1, 0]
    with pytest.raises(IndexError):
        stack.set_index(4)


def test_set_value_over_array_and_back_keeps_bits():
    p = Project.new("x")
    a = np.array([np.nan, -0.0, 1e-310], dtype=">f8")
    p.set_array("k", a)
    stack = CommandStack()
    stack.push(SetValue(p, "k", "replaced"))
    stack.push(DeleteKey(p, "k"))
    stack.undo()
    stack.undo()
    b = p.get_array("k")
    assert b.dtype.str == ">f8" and b.tobytes() == a.tobytes()


def test_int_merge_id_for_qt():
    p = Project.new("x")
    a = SetValue(p, "k", 1, merge_id="drag:k")
    b = SetValue(p, "k", 2, merge_id="drag:k")
    assert a.int_merge_id() == b.int_merge_id() >= 0
    assert a.int_merge_id() != SetValue(p, "k", 1, merge_id="drag:j").int_merge_id()
    assert SetValue(p, "k", 1).int_merge_id() == -1
    assert SetValue(p, "k", 1, merge_id=7).int_merge_id() == 7
    assert a.int_merge_id() == 276722730  # CRC-32: the same in every process (unlike hash())
    assert isinstance(a.merge_id, int) and int(a.merge_id) == a.int_merge_id()
    with pytest.raises(ValueError):
        SetValue(p, "k", 1, merge_id=-3)
