"""Done-when figure: the generic head's proportions are human, measured against the real ICT
face. After a similarity Procrustes on the FPs both share, the template's FPs lie within 6 mm RMS
of the ICT neutral's Multi-PIE 68 landmarks (two random ICT identities differ by a median of
about 4 mm on the same measure)."""

from __future__ import annotations

import numpy as np

from app.io.template_io import load_builtin_template
from app.model.template import FP_TO_MULTIPIE68, fp_landmark_rms, similarity_align


def test_fp_rms_to_ict_landmarks(ict_dir):
    raw = np.load(ict_dir / "ict_face_model_light.npz")
    lm_idx = raw["landmarks_multipie68"]
    neutral_lm = raw["neutral"][lm_idx].astype(np.float64) * 10.0
    t = load_builtin_template()
    rms, names = fp_landmark_rms(t, neutral_lm)

    # for scale: pairs of random ICT identities (unit-variance coefficients) on the same FPs
    deltas = raw["identity_deltas"][:, lm_idx].astype(np.float64) * 10.0   # (100, 68, 3)
    rng = np.random.default_rng(0)
    sel = [list(FP_TO_MULTIPIE68[n]) for n in names]

    def fp_of(lm):
        return np.array([lm[s].mean(axis=0) for s in sel])

    pair = []
    for _ in range(200):
        a = neutral_lm + np.tensordot(rng.standard_normal(100), deltas, axes=1)
        b = neutral_lm + np.tensordot(rng.standard_normal(100), deltas, axes=1)
        pair.append(similarity_align(fp_of(a), fp_of(b))[1])
    print(f"\ngeneric head vs ICT neutral: {rms:.2f} mm RMS on {len(names)} shared FPs "
          f"(two random ICT faces: median {np.median(pair):.2f} mm)")
    assert len(names) >= 35
    assert rms < 6.0
