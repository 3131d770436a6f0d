"""What a performance is played on, and new performances from text or phoneme files.

A :class:`PerformanceRig` bundles the character (its template), the Viseme Space and the
character's personalised visemes; :meth:`PerformanceRig.bake` turns a
:class:`~app.model.animation.performance.PerformanceDoc` into an
:class:`~app.model.animation.clip.AnimationClip` through the same :func:`app.model.animation.animate.
animate_performance` the CLI uses, caching the expression fields so that an edit re-bakes in
milliseconds. :func:`load_rig` finds the character (a project character, or the built-in
default face) and the speech model (cached); :func:`new_performance` makes a document from
text (espeak-ng speech, aligned) or a phoneme file. Both take a ``progress`` callback, so the
GUI runs them in a worker with a cancel button.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import UserError
from app.model.common.progress import ProgressFn, report, sub_progress

PHONEME_SUFFIXES = {".textgrid": "textgrid", ".lab": "lab", ".tsv": "tsv", ".csv": "tsv",
                    ".pho": "pho"}


@dataclass(eq=False)
class PerformanceRig:
    """``character`` a :class:`~app.model.face_space.character.Character`; ``space`` its Viseme Space
    (``components`` (16, n, 3)); ``visemes`` name -> personalised point (``.mean`` (16,),
    ``.cov`` (16, 16))."""

    character: object
    space: object
    visemes: dict
    _fields: dict = field(default_factory=dict)
    viseme_set: object = None              # every reference person's captured visemes
    personalised: dict | None = None
    viseme_source: str = ""                # "" personalised, else a reference person id
    #: the reference library's faces (id, is a reference person), each a possible character
    library_faces: list = field(default_factory=list)

    @property
    def persons(self) -> list[str]:
        """Reference persons whose captured visemes can stand in for the personalised ones."""
        return list(getattr(self.viseme_set, "persons", {}) or {})

    def use_visemes(self, person: str = "") -> None:
        """Play on the visemes captured on reference ``person`` ("" : the personalised ones)."""
        if self.personalised is None:
            self.personalised = self.visemes
        if not person:
            self.visemes, self.viseme_source = self.personalised, ""
            return
        persons = getattr(self.viseme_set, "persons", {}) or {}
        if person not in persons:
            raise UserError(f"no visemes captured on {person!r}; the speech model has "
                            f"{', '.join(persons) or 'none'}")
        copy = getattr(self.viseme_set, "copy_from", None)       # keeps the phoneme targets
        self.visemes = copy(person) if copy is not None else dict(persons[person])
        self.viseme_source = person

    @property
    def template(self):
        return self.character.template

    @property
    def dim(self) -> int:
        return int(np.asarray(self.space.components).shape[0])

    @property
    def viseme_names(self) -> list[str]:
        return list(self.visemes)

    def _emotion_fields(self, doc) -> dict:
        from app.model.animation.emotions import expression_fields

        missing = sorted({e.name for e in doc.emotions} - set(self._fields))
        if missing:
            self._fields.update(expression_fields(self.template, missing))
        return self._fields

    def bake(self, doc):
        """(AnimationClip) of ``doc`` with the animator's edits; fills ``doc.curves``."""
        from app.model.animation.animate import animate_performance

        return animate_performance(doc, self.template, self.space, self.visemes,
                                   emotion_fields=self._emotion_fields(doc),
                                   articulation=self.articulation)

    @property
    def articulation(self) -> float:
        """The character's articulation strength (``meta["articulation"]``, default 1)."""
        from app.model.animation.animate import check_articulation

        meta = getattr(self.character, "meta", None) or {}
        return check_articulation(meta.get("articulation", 1.0), "character articulation")

    def generated_curves(self, doc) -> np.ndarray:
        """(T, 16) the curves as generated, without the animator's viseme edits."""
        from app.model.animation.animate import articulate, speech_curves
        from app.model.animation.trajectory import frame_times

        times = frame_times(doc.start, doc.end, doc.fps)
        c = speech_curves(doc.generated_instances, self.visemes, times, variant=doc.variant,
                          lam=doc.lam, hold=doc.hold)
        return articulate(c, self.space, self.template,
                          self.articulation * float(doc.articulation))


def load_rig(project=None, character: str = "", *, progress: ProgressFn | None = None
             ) -> PerformanceRig:
    """The rig of ``character`` with the project's Viseme Space when it has one, else the
    cached default speech model; the visemes personalised to the character.

    ``character``: "" or "default" the built-in default face; a character of ``project``
    (designed in Face Space, fitted in Remesh); else a face of the reference library by its
    id (as ``viseme-studio animate --character``). A character without Face Space weights (a
    fitted scan) gets them from the affine projection of its skin onto the reference
    persons, as a designed face does."""
    from app.io import speech_model

    report(progress, 0.0, "reference library")
    library = speech_model.default_library()
    if character in ("", "default"):
        ch = speech_model.default_character(library)
    else:
        from app.io.project.characters import list_characters, load_character

        if project is not None and character in list_characters(project):
            ch = load_character(project, character)
        elif character in {p.id for p in library.persons}:
            from app.model.face_space.character import character_from_person

            ch = character_from_person(library, character)
        else:
            have = list_characters(project) if project is not None else []
            raise UserError(f"no character {character!r}: the project has "
                            f"{', '.join(have) or 'none'}, and it is no face of the reference "
                            "library")
    if ch.weights is None:
        from dataclasses import replace

        from app.model.face_space.character import project_onto_references

        if ch.template.n_vertices != library.template.n_vertices:
            raise UserError(f"character {ch.name!r} has no Face Space weights and is not on the "
                            "reference persons' template: it cannot be personalised")
        weights, _ = project_onto_references(library, ch.template.vertices)
        ch = replace(ch, weights=weights)
    report(progress, 0.1, "speech model")
    from app.io.project.viseme_space import has_viseme_space, load_viseme_space

    if project is not None and has_viseme_space(project):       # the project's own, as the CLI
        space, vis, _ = load_viseme_space(project)
    else:
        space, vis = speech_model.default_speech_model(
            library, progress=sub_progress(progress, 0.1, 0.95))
    if space.n_vertices != ch.template.n_vertices:
        raise UserError(f"character {ch.name!r} has {ch.template.n_vertices} skin vertices, the "
                        f"speech model {space.n_vertices}: not the same topology")
    report(progress, 1.0, "visemes personalised")
    own = vis.personalise(ch.weights)            # keeps its phoneme targets (.targets)
    return PerformanceRig(ch, space, own, viseme_set=vis, personalised=own,
                          library_faces=[(p.id, bool(p.is_reference)) for p in library.persons])


def speech_folder() -> Path:
    """Where synthesised speech of text performances is kept (beside the speech model cache)."""
    from app.io.speech_model import cache_dir

    return cache_dir() / "speech"


def new_performance(name: str, *, text: str | None = None, phonemes: str | Path | None = None,
                    audio: str | Path | None = None, transcript: str | Path | None = None,
                    fps: float = 25.0, character: str = "",
                    min_pause: float | None = None, bilabial_lead: float = 0.03,
                    progress: ProgressFn | None = None):
    """A :class:`PerformanceDoc` from ``text`` (synthesised with espeak-ng, aligned; the WAV is
    kept in :func:`speech_folder`), from ``audio`` + ``transcript`` (aligned), from ``audio``
    alone (words recognised, then aligned; the phone loop where unsure), or from a
    ``phonemes`` file (TextGrid, lab, TSV/CSV, pho; with an optional ``audio`` file whose time
    0 is the phonemes' time 0). What the user should know (the recognition path and words,
    placeholder labels) is in ``doc.transcription.meta["notes"]``."""
    from app.model.animation.performance import PerformanceDoc
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.transcription import transcribe

    defaults = animation_defaults()
    if sum(x is not None for x in (text, phonemes, transcript)) > 1 or (
            text is None and phonemes is None and audio is None and transcript is None):
        raise UserError("give a text, a phoneme file, or an audio file (with or without its "
                        "transcript)")
    notes: list[str] = []
    if audio is not None and text is None and phonemes is None and transcript is None:
        from app.io.speech_input import recognise_file, recognition_notes

        res = recognise_file(audio, progress=sub_progress(progress, 0.0, 0.9))
        track, notes = res.track, recognition_notes(res)
        source = {"kind": "audio", "path": str(audio), "recognition": res.path,
                  "recognised": res.text}
        audio_path = str(audio)
    elif transcript is not None:
        from app.io.speech_input import align_files

        if audio is None:
            raise UserError("a transcript goes with the audio file it transcribes")
        res = align_files(audio, transcript, progress=sub_progress(progress, 0.0, 0.9))
        track = res.track
        source = {"kind": "audio", "path": str(audio), "transcript": str(transcript)}
        audio_path = str(audio)
    elif text is not None:
        from app.io.speech_input import text_track

        if not text.strip():
            raise UserError("the text to speak is empty")
        folder = speech_folder()
        folder.mkdir(parents=True, exist_ok=True)
        digest = hashlib.sha1(text.strip().encode("utf-8")).hexdigest()[:12]
        wav = folder / f"{digest}.wav"
        track, _ = text_track(text.strip(), wav, progress=sub_progress(progress, 0.0, 0.9))
        source, audio_path = {"kind": "text", "text": text.strip()}, str(wav)
    else:
        from app.io.phoneme_files import read_phonemes

        p = Path(phonemes)
        kind = PHONEME_SUFFIXES.get(p.suffix.lower())
        if kind is None:
            raise UserError(f"{p}: not a phoneme file (use .TextGrid, .lab, .tsv, .csv or .pho)")
        report(progress, 0.2, f"reading {p.name}")
        track = read_phonemes(p)
        notes = list(track.warnings)
        source, audio_path = {"kind": kind, "path": str(p)}, None
        if audio is not None:
            from app.io.audio import read_audio

            a = read_audio(audio, rate=None, check=False)
            if a.duration < track.end - 0.05:
                raise UserError(f"{audio}: the audio lasts {a.duration:.2f} s but the phonemes "
                                f"run to {track.end:.2f} s")
            audio_path = str(audio)
    report(progress, 0.95, "visemes")
    tr = transcribe(track, bilabial_lead=bilabial_lead,
                    min_pause=defaults["min_pause"] if min_pause is None else min_pause)
    doc = PerformanceDoc(name=name, source=source, transcription=tr, character=character,
                         fps=fps, variant=defaults["variant"], audio=audio_path)
    if notes:
        tr.meta["notes"] = notes
    report(progress, 1.0, "performance ready")
    return doc


def reread_transcription(doc, *, min_pause: float | None = None,
                         bilabial_lead: float | None = None):
    """The transcription of ``doc``'s phonemes again: a phoneme file is read anew (it may have
    been corrected), other sources re-use the stored phoneme track."""
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.transcription import transcribe

    track = doc.transcription.phonemes
    if doc.source.get("kind") in PHONEME_SUFFIXES.values() and doc.source.get("path"):
        from app.io.phoneme_files import read_phonemes

        phone_map = None
        if doc.source.get("phone_map"):
            from app.io.phone_map import read_phone_map

            phone_map = read_phone_map(doc.source["phone_map"])
        track = read_phonemes(Path(doc.source["path"]), phone_map=phone_map)
    mp = (animation_defaults()["min_pause"] if min_pause is None else min_pause)
    bl = doc.transcription.bilabial_lead if bilabial_lead is None else bilabial_lead
    return transcribe(track, bilabial_lead=bl, min_pause=mp)
