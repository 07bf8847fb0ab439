"""Stage 1, audio analysis: phoneme segmentation of speech with HMMs.

``segment(audio, transcript)`` (:mod:`~rewrite.audio.segmenter`) force-aligns a transcript (or, without one, recognises phones
freely) and returns a :class:`Segmentation`: timed words and phones with confidence scores, and
their triphones. Pieces, in data-flow order:

* :mod:`~rewrite.audio.text`, :mod:`~rewrite.audio.lexicon`, :mod:`~rewrite.audio.g2p`:
  transcript -> words -> pronunciations (CMUdict variants, letter-to-sound for the rest).
* :mod:`~rewrite.audio.condition`: a standard level, long silence at the ends left out.
* :mod:`~rewrite.audio.features`: 13 MFCC + deltas + delta-deltas, 10 ms hop, per-utterance CMVN.
* :mod:`~rewrite.audio.acoustic`: :class:`~rewrite.audio.acoustic.PhoneModel`, what the decoder
  runs, and our three-state phone HMMs with GMM emissions (trained by :mod:`tools.train`, shipped
  in ``models/acoustic``); :mod:`~rewrite.audio.sphinx_model`, :mod:`~rewrite.audio.sphinx_features`,
  :mod:`~rewrite.audio.sphinx_adapt`: CMU Sphinx's speaker-independent model, its front end and
  its adaptation; :mod:`~rewrite.audio.choice`: which of the two segments a recording.
* :mod:`~rewrite.audio.adapt`: the GMM model for a voice, MLLR / MAP adaptation to a recording.
* :mod:`~rewrite.audio.decode`: Viterbi over composite HMM graphs (bounded memory, linear time);
  :mod:`~rewrite.audio.align` (forced alignment) and :mod:`~rewrite.audio.recognize` (phone loop
  with a phone bigram) build the graphs.
* :mod:`~rewrite.audio.doubt`: the warnings on doubtful parts of an alignment.
* :mod:`~rewrite.audio.segmentation`: the result and its TextGrid/JSON files;
  :mod:`~rewrite.audio.given` (:func:`read_alignment`): an alignment made elsewhere, checked
  against its audio.
"""

from rewrite.audio.given import read_alignment
from rewrite.audio.segmentation import Interval, Segmentation, SegmentationError, Triphone, read
from rewrite.audio.segmenter import ACOUSTIC_DEFAULT, segment, segment_or_read

__all__ = ["segment", "segment_or_read", "read_alignment", "Segmentation", "Interval", "Triphone", "SegmentationError",
           "read", "ACOUSTIC_DEFAULT"]
