"""What the demo runs: the full pipeline or the reduced ``--quick`` one (fewer takes and frames,
a coarser scan, a smaller video)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

#: The sentence the new face speaks (espeak-ng says it; the alignment gives its phonemes).
TEXT = "Please put the blue book back on the top shelf."
#: The quick run's sentence: the library's p07, which the quick takes read (espeak-ng's phonemes
#: of it give visemes that two takes of p07 all contain; those of TEXT need one p07 lacks).
QUICK_TEXT = "Mother measured the thick rope with a yellow ruler."


@dataclass(frozen=True)
class DemoConfig:
    """``persons`` read ``sentences`` (one take each) in front of the simulated capture studio;
    the new face ``face`` (None: the library's default face, the first that is not a reference
    person) is scanned, fitted and made to speak ``text``; the realism table compares it with
    its own ground truth on ``eval_sentences`` (never rendered, never used to build)."""

    quick: bool = False
    face: str | None = None
    persons: tuple[str, ...] = tuple(f"ref{k:02d}" for k in range(10))
    sentences: tuple[str, ...] = ("p02", "p06", "p09")
    size: tuple[int, int] = (640, 480)
    frames: int | None = None              # frames per take (None: the whole sentence)
    scan_angles: int = 512
    scan_height_step: float = 1.0
    text: str = TEXT
    eval_sentences: tuple[str, ...] = ("h01", "h02", "h03", "h04")
    min_frames: int = 2                    # frames a viseme needs in a person's takes
    use_filled: bool = False               # count gap-filled samples (build --use-filled)
    video_size: tuple[int, int] = (640, 480)
    picture_px: int = 320                  # panel size of the pictures
    seed: int = 0

    def to_json(self) -> dict:
        return asdict(self)


def quick_config(face: str | None = None) -> DemoConfig:
    """Two reference persons reading one sentence (p07 of the library), the new face speaking
    that sentence's text, a coarser scan, a smaller video: the pipeline end to end in about a
    minute. Its realism table is on that sentence read by the new face (the takes are other
    persons'; the new face never read it) because two takes of one sentence cannot give the
    visemes of the held-out sentences.
    Gap-filled samples count (``viseme-space build --use-filled``): with the tracked-only rule
    a take that loses most of its lip dots for a few frames loses a viseme of its sentence, and
    with two takes there is no other take to give it."""
    return DemoConfig(quick=True, face=face, persons=("ref00", "ref01"), sentences=("p07",),
                      text=QUICK_TEXT, scan_angles=256, scan_height_step=2.0,
                      eval_sentences=("p07",),
                      min_frames=1, use_filled=True, video_size=(320, 240), picture_px=220)


def full_config(face: str | None = None) -> DemoConfig:
    """All ten reference persons, three train sentences each (p02, p06, p09: the fewest that
    give every person all 20 visemes), the held-out sentences for the realism table."""
    return DemoConfig(face=face)
