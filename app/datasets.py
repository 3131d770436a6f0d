"""Where third-party data lives: ``$VISEME_STUDIO_DATA`` or ``../shared/data`` beside the checkout.

The data is never copied into the repository; tests skip with a reason when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path | None:
    """The folder holding ``ict-facekit/``, ``mfa-aligned-speech/`` ... or None if absent.

    ``$VISEME_STUDIO_DATA``, when set, is the only place looked at (an empty or missing folder
    hides ``../shared/data``: how CI runs the tests as a fresh clone without the data would);
    otherwise ``../shared/data`` beside the checkout."""
    env = os.environ.get("VISEME_STUDIO_DATA")
    c = Path(env).expanduser() if env else _REPO.parent / "shared" / "data"
    return c if c.is_dir() else None


def dataset(name: str) -> Path | None:
    """Path of one dataset folder (e.g. ``"ict-facekit"``) or None if it is not there."""
    root = shared_data_dir()
    if root is None:
        return None
    p = root / name
    return p if p.exists() else None
