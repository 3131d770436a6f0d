"""The performance document (SPEC steps 8-9): one talking-head take an animator works on.

A :class:`PerformanceDoc` holds what the performance is made from and what the animator changed,
never the baked vertices:

* ``source``: where the phonemes came from (``{"kind": "text"|"audio"|"textgrid"|"lab"|"tsv"|
  "pho"|"library", ...}`` with the text or file path);
* ``transcription``: the phoneme track, viseme instances and tongue track
  (:class:`app.model.speech.transcription.Transcription`);
* ``character``: the name of the character (a project character, or "" for the built-in
  default face), ``fps`` and the trajectory settings (``variant``, ``lam``, ``hold``; None: the
  evaluated defaults of ``resources/animation/defaults.json``);
* ``edits``: the animator's layer on top of the generated performance, one :class:`VisemeEdit`
  per changed viseme instance (new timing, an offset of its point in Viseme Space), filled by
  the timeline editor;
* ``emotions``: :class:`~app.model.animation.emotions.EmotionTrack` s (keyed intensity curves);
* ``audio``: the sound file whose time 0 is the performance's time 0, or None;
* ``curves``: the generated Viseme Space curves (T, 16) at ``fps`` (derived, kept so that the
  timeline can show the generated and the edited curve together; regenerated on demand).

Qt-free; :mod:`app.io.project.performances` stores several of them in a project.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from app.errors import UserError
from app.model.animation.emotions import EmotionTrack
from app.model.speech.transcription import Transcription, VisemeInstance

FORMAT = "viseme-studio.performance"
VERSION = 1
SOURCE_KINDS = ("text", "audio", "textgrid", "lab", "tsv", "pho", "library", "transcription")


@dataclass
class VisemeEdit:
    """The animator's change of viseme instance ``index``: ``start``/``end`` (s, None = as
    generated), ``offset`` (d,) added to its point in Viseme Space (None = none), ``viseme``
    another viseme in its place (None = as transcribed) and ``weight`` a factor on its
    attraction (the key's covariance is divided by it; None = 1)."""

    index: int
    start: float | None = None
    end: float | None = None
    offset: list[float] | None = None
    viseme: str | None = None
    weight: float | None = None

    def to_json(self) -> dict:
        d = {"index": self.index, "start": self.start, "end": self.end, "offset": self.offset}
        if self.viseme is not None:
            d["viseme"] = self.viseme
        if self.weight is not None:
            d["weight"] = self.weight
        return d

    @classmethod
    def from_json(cls, d: dict) -> VisemeEdit:
        off = d.get("offset")
        return cls(int(d["index"]), None if d.get("start") is None else float(d["start"]),
                   None if d.get("end") is None else float(d["end"]),
                   None if off is None else [float(x) for x in off],
                   None if d.get("viseme") is None else str(d["viseme"]),
                   None if d.get("weight") is None else float(d["weight"]))


@dataclass(eq=False)
class PerformanceDoc:
    name: str
    source: dict
    transcription: Transcription
    character: str = ""
    fps: float = 25.0
    variant: str | None = None
    lam: float | None = None
    hold: float | None = None
    edits: list[VisemeEdit] = field(default_factory=list)
    emotions: list[EmotionTrack] = field(default_factory=list)
    audio: str | None = None
    curves: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise UserError(f"performance name {self.name!r} must be non-empty and without '/'")
        if self.source.get("kind") not in SOURCE_KINDS:
            raise UserError(f"performance {self.name}: unknown phoneme source "
                            f"{self.source.get('kind')!r}")
        if self.variant is not None and self.variant not in ("full", "radius", "equal"):
            raise UserError(f"performance {self.name}: unknown trajectory variant "
                            f"{self.variant!r}")
        if not 1.0 <= float(self.fps) <= 240.0:
            raise UserError(f"performance {self.name}: frame rate {self.fps} is outside 1-240")

    # ----------------------------------------------------------------------------- edited view
    @property
    def generated_instances(self) -> list[VisemeInstance]:
        return list(self.transcription.visemes)

    def instances(self) -> list[VisemeInstance]:
        """The viseme instances with the animator's timing edits applied (checked: sorted,
        positive lengths, no overlaps)."""
        out = list(self.transcription.visemes)
        for e in self.edits:
            if not 0 <= e.index < len(out):
                raise UserError(f"performance {self.name}: an edit refers to viseme instance "
                                f"{e.index + 1}, but there are {len(out)}")
            v = out[e.index]
            out[e.index] = replace(v, start=v.start if e.start is None else e.start,
                                   end=v.end if e.end is None else e.end,
                                   viseme=v.viseme if e.viseme is None else e.viseme)
        for k, v in enumerate(out):
            if not v.end > v.start:
                raise UserError(f"performance {self.name}: viseme instance {k + 1} ({v.viseme}) "
                                "ends before it starts")
            if k and v.start < out[k - 1].end - 1e-6:
                raise UserError(f"performance {self.name}: viseme instances {k} and {k + 1} "
                                "overlap")
        return out

    def offsets(self) -> dict[int, np.ndarray]:
        """instance index -> (d,) offset of its Viseme Space point."""
        return {e.index: np.asarray(e.offset, dtype=np.float64)
                for e in self.edits if e.offset is not None}

    def weights(self) -> dict[int, float]:
        """instance index -> attraction factor (only the changed ones)."""
        return {e.index: float(e.weight) for e in self.edits if e.weight is not None}

    @property
    def start(self) -> float:
        return float(self.transcription.phonemes.start)

    @property
    def end(self) -> float:
        return float(self.transcription.phonemes.end)

    # ----------------------------------------------------------------------------------- JSON
    def to_json(self) -> dict:
        """The document without its arrays (``curves`` is stored beside it)."""
        return {
            "format": FORMAT, "version": VERSION, "name": self.name, "source": dict(self.source),
            "transcription": self.transcription.to_json(), "character": self.character,
            "fps": float(self.fps), "variant": self.variant, "lam": self.lam, "hold": self.hold,
            "edits": [e.to_json() for e in self.edits],
            "emotions": [e.to_json() for e in self.emotions], "audio": self.audio,
        }

    @classmethod
    def from_json(cls, d: dict, curves: np.ndarray | None = None) -> PerformanceDoc:
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise UserError("not a viseme-studio performance (missing format tag)")
        try:
            if int(d.get("version", 0)) > VERSION:
                raise UserError(f"performance version {str(d.get('version'))[:20]} is newer than "
                                f"this program")
            return cls(name=str(d["name"]), source=dict(d["source"]),
                       transcription=Transcription.from_json(d["transcription"]),
                       character=str(d.get("character", "")), fps=float(d.get("fps", 25.0)),
                       variant=None if d.get("variant") is None else str(d["variant"]),
                       lam=None if d.get("lam") is None else float(d["lam"]),
                       hold=None if d.get("hold") is None else float(d["hold"]),
                       edits=[VisemeEdit.from_json(e) for e in d.get("edits", [])],
                       emotions=[EmotionTrack.from_json(e) for e in d.get("emotions", [])],
                       audio=d.get("audio"), curves=curves)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as err:
            raise UserError(f"broken performance {str(d.get('name', '?'))[:60]!r}: "
                            f"{type(err).__name__}: {str(err)[:120]!r}") from None


def check_performance_json(value) -> str | None:
    """A project value schema: None when ``value`` is a loadable performance, else the problem."""
    try:
        PerformanceDoc.from_json(value)
    except UserError as err:
        return str(err)
    return None
