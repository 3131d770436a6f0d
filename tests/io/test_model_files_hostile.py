"""The Face Space file and the cached speech model are read through the guarded .npz reader:
a damaged file, a single .npy or a named pipe in their place gets one clear line (a pipe used to
block the reader forever)."""

import os

import pytest

from app.errors import InputFileError
from app.io.face_space_io import load_face_space
from app.io.speech_model import load_speech_model

READERS = [(load_face_space, "Face Space file"), (load_speech_model, "speech model")]


@pytest.mark.parametrize("reader,what", READERS)
@pytest.mark.parametrize("content,expect", [
    (b"", "empty"),
    (b"PK\x03\x04garbage", "damaged"),
    (b"\x93NUMPY\x01\x00", "single .npy"),
    (b"just text", "not an .npz"),
])
def test_damaged_files_are_named(tmp_path, reader, what, content, expect):
    p = tmp_path / "model.npz"
    p.write_bytes(content)
    with pytest.raises(InputFileError) as err:
        reader(p)
    msg = str(err.value)
    assert str(p) in msg and expect in msg and "\n" not in msg


@pytest.mark.parametrize("reader,what", READERS)
def test_a_named_pipe_is_refused_at_once(tmp_path, reader, what):
    p = tmp_path / "model.npz"
    os.mkfifo(p)
    with pytest.raises(InputFileError, match="named pipe"):
        reader(p)
