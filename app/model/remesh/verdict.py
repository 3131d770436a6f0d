"""Whether a fit can be accepted: coverage of the face and landmark confidences (issue 26).

A fit is **poor** when less than :data:`COVERAGE_FLOOR` of the template's face (the region
``face`` without its cavities: nostrils, inner mouth, eye corners, eye surface) took the scan's
surface in the projection step, or when any landmark found automatically has a confidence below
:data:`CONFIDENCE_FLOOR`. A poor fit is reported as such (CLI, tab), with the landmarks worst
first, so that a technician drags those before accepting; it is never reported as done.

Landmark confidences are calibrated (see :mod:`app.model.remesh.features`): a confidence ``c``
means that about ``c`` of the landmarks found with that confidence on the development set lay
within :data:`app.model.remesh.features.CALIBRATION_MM` of the true point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The share of the template's face that must land on the scan surface.
COVERAGE_FLOOR = 0.8
#: The confidence every automatically found landmark must reach.
CONFIDENCE_FLOOR = 0.5
#: Landmarks a fit must have (found or placed): nose, pupils, mouth corners, chin.
REQUIRED = ("9.3", "3.5", "3.6", "8.3", "8.4", "2.1")


@dataclass
class FitVerdict:
    """``ok`` False: the fit missed (``reasons`` say why). ``face_coverage`` / ``skin_coverage``
    the share of the face / of all the skin that lies on the scan; ``worst`` the landmarks by
    rising confidence (user-placed ones last); ``weak`` those below the floor."""

    ok: bool
    face_coverage: float
    skin_coverage: float
    worst: list[tuple[str, float]] = field(default_factory=list)
    weak: list[str] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)

    def message(self, names: dict[str, str] | None = None) -> str:
        """One plain sentence for people."""
        names = names or {}
        if self.ok:
            return (f"good fit: {100 * self.face_coverage:.0f}% of the face on the scan, every "
                    f"landmark at confidence {CONFIDENCE_FLOOR:.1f} or more")
        head = "POOR FIT, not done: " + "; ".join(self.reasons)
        if self.weak:
            head += ". Check first: " + ", ".join(
                f"{n} {names.get(n, '')} ({c:.2f})".replace("  ", " ")
                for n, c in self.worst if n in self.weak)
        return head

    def to_json(self) -> dict:
        return {"ok": self.ok, "face_coverage": round(self.face_coverage, 4),
                "skin_coverage": round(self.skin_coverage, 4), "weak_landmarks": self.weak,
                "reasons": self.reasons}


def judge_fit(template, projected: np.ndarray, landmarks: dict) -> FitVerdict:
    """The verdict of a fit: ``projected`` (n,) bool skin vertices on the scan, ``landmarks``
    name -> :class:`app.model.remesh.features.Feature` (cue "user" for placed ones). Only
    calibrated confidences are held against the floor (a landmark without a calibration, e.g.
    the chin boss, is shown but not judged); a missing :data:`REQUIRED` landmark makes the fit
    poor."""
    from app.model.remesh.features import is_calibrated

    n = len(projected)
    face = np.zeros(n, dtype=bool)
    face[template.regions.get("face", np.arange(n))] = True
    for reg in ("cavities", "eye_surface", "nostrils", "inner_mouth", "eye_corners"):
        if reg in template.regions:
            face[template.regions[reg]] = False
    face_cov = float(projected[face].mean()) if face.any() else 0.0
    skin_cov = float(np.mean(projected)) if n else 0.0
    worst = sorted(((k, float(f.confidence)) for k, f in landmarks.items()),
                   key=lambda kv: (landmarks[kv[0]].cue == "user", kv[1]))
    weak = [k for k, c in worst if landmarks[k].cue != "user" and c < CONFIDENCE_FLOOR
            and is_calibrated(k, landmarks[k].cue)]
    missing = [k for k in REQUIRED if k not in landmarks
               and k in getattr(template, "feature_points", {k: 0})]
    reasons = []
    if missing:
        reasons.append("not found: " + ", ".join(missing))
    if face_cov < COVERAGE_FLOOR:
        reasons.append(f"only {100 * face_cov:.0f}% of the face lies on the scan (needs "
                       f"{100 * COVERAGE_FLOOR:.0f}%)")
    if weak:
        reasons.append(f"{len(weak)} landmark{'s' if len(weak) > 1 else ''} below confidence "
                       f"{CONFIDENCE_FLOOR:.1f}")
    return FitVerdict(not reasons, face_cov, skin_cov, worst, weak, reasons)
