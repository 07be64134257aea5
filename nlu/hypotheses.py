"""What a speech recogniser heard: N-best hypotheses of timed words, the input `nlu.ranking` ranks.

`voice/recogniser.py` fills them from Vosk's N-best JSON; nlu reads them without knowing the
recogniser. A score is the recogniser's total lattice score (higher is better); `posteriors()`
turns an N-best list's scores into shares of its probability mass.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

UNK = "[unk]"  # a word the grammar recogniser heard but does not know


@dataclass(frozen=True)
class Word:
    """One recognised word with its time in seconds from the start of the utterance audio."""

    word: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Hypothesis:
    """One entry of a recogniser's N-best list."""

    words: tuple[Word, ...]
    score: float  # the total lattice score (higher is better); summed over segments

    @property
    def text(self) -> str:
        return " ".join(w.word for w in self.words)

    @property
    def known_words(self) -> tuple[Word, ...]:
        return tuple(w for w in self.words if w.word != UNK)

    @property
    def known_text(self) -> str:
        """The words without `[unk]`."""
        return " ".join(w.word for w in self.known_words)

    @property
    def unk_fraction(self) -> float:
        return 1.0 - len(self.known_words) / len(self.words) if self.words else 0.0


def posteriors(hypotheses: list[Hypothesis]) -> list[float]:
    """Softmax of the N-best scores: each hypothesis's share of the listed probability mass."""
    if not hypotheses:
        return []
    top = max(h.score for h in hypotheses)
    weights = [math.exp(h.score - top) for h in hypotheses]
    total = sum(weights)
    return [w / total for w in weights]


_PRONOUN_I = re.compile(r"\b(i)('m|'d|'ll|'ve)?\b")


def truecase(text: str) -> str:
    """Recognisers write lower case; the English pronoun "I" is restored so a spoken say-payload
    reads as the typed one ("say I would like to order a cup of coffee")."""
    return _PRONOUN_I.sub(lambda m: "I" + (m.group(2) or ""), text)
