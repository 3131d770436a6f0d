"""SPEC step 7, speech: phoneme tracks, forced alignment (pocketsphinx, espeak-ng) and phonemes -> visemes.
Takes audio, text or phone labels; gives time-stamped phonemes and viseme instances.
"""
