"""Where third-party data lives: ``$VISEME_STUDIO_DATA`` or ``../shared/data`` beside the checkout.

The data is never copied into the repository; tests skip with a reason when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path | None:
    """The folder holding ``ict-facekit/``, ``mfa-aligned-speech/`` ... or None if absent."""
    env = os.environ.get("VISEME_STUDIO_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(_REPO.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


def dataset(name: str) -> Path | None:
    """Path of one dataset folder (e.g. ``"ict-facekit"``) or None if it is not there."""
    root = shared_data_dir()
    if root is None:
        return None
    p = root / name
    return p if p.exists() else None
