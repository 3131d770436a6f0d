"""The small library's Viseme Space, built once per test process (model, io, CLI and GUI tests
share it): 4 reference persons x 1 train sentence, visemes the sentence lacks left out."""

from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def small_build():
    """``(library, training data, space, visemes, warp errors)``."""
    from app.io.library_io import build_default_library
    from app.model.viseme_space.space import fit_viseme_space
    from app.model.viseme_space.training import WarpErrors, library_training_data

    lib = build_default_library(small=True)
    werr = WarpErrors()
    data = library_training_data(lib, warp_errors=werr)
    space, vis = fit_viseme_space(data, lib.template, missing="skip")
    return lib, data, space, vis, werr
