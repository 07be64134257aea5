"""The daemon's ears: the voice path (VAD + Vosk, voice/transcriber.py) shared by its inputs.

The grammar recogniser knows the robots' names ("run get coffee on bravo"): the names the
conversation follows (`follow`, the robots whose `alive` tokens are up) are read again every
`NAMES_POLL_S`; a new set gets its grammar built in the background (voice/fsg.py caches it by
hash) and swapped in on the ears' own thread, so between utterances, never during one. A name
with a word the speech model does not know cannot be heard; that is logged once per name.
"""

from __future__ import annotations

import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

from api.assistant import printable
from assistant.log import warn

NAMES_POLL_S = 0.5  # how often the followed robot names are read again


def unheard_words(names, model) -> dict[str, list[str]]:
    """{name: [its spoken words the model does not know]} for the names that cannot be heard."""
    from voice.fsg import spoken_robot

    out = {}
    for name in names:
        missing = [w for w in spoken_robot(name).split() if model.vosk_model_find_word(w) < 0]
        if missing or not spoken_robot(name):
            out[name] = missing
    return out


def grammar_decoders(model_path, robots: tuple[str, ...], leads_ms: tuple[int, ...]):
    """The grammar recogniser's decoders (one per frame shift) for a grammar that names
    `robots`, and the grammar words the model does not know: (decoders, missing, model)."""
    from voice.fsg import grammar_model_dir
    from voice.model import decoding_model_dir, find_model, load_model
    from voice.recogniser import VoskDecoder

    path = find_model(model_path)
    free_dir, dither = decoding_model_dir(path)
    model = load_model(free_dir)
    grammar_dir, missing = grammar_model_dir(path, model, robots=tuple(robots))
    grammar_model = load_model(grammar_dir)
    return [VoskDecoder(grammar_model, dither=dither, lead_ms=lead) for lead in leads_ms], \
        missing, model


class Ears:
    """The voice path (VAD + Vosk, voice/transcriber.py), opened on first use and shared by the
    inputs. Every utterance is recognised on one worker thread of its own: a Transcriber is one
    stream at a time (its decoders then run on their own threads, voice/recogniser.py)."""

    def __init__(self, model: str | None = None, vad=None, robots: tuple[str, ...] = (),
                 **options):
        """`robots`: the names the grammar knows from the start (`follow` adds the others).
        `options`: the Transcriber's other settings (e.g. `level=None`: no streaming gain)."""
        self.model = model
        self.vad = vad
        self.options = options
        self.robots: tuple[str, ...] = tuple(sorted(set(robots)))  # the names the grammar has
        self._transcriber = None
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="teachbot-ears")
        self._names: Callable[[], tuple[str, ...]] | None = None
        self._follower: threading.Thread | None = None
        self._stop = threading.Event()
        self._warned: set[str] = set()

    def _open(self):
        if self._transcriber is None:
            from voice.transcriber import Transcriber

            transcriber = Transcriber(self.model, vad=self.vad, **self.options).open()
            self._transcriber = transcriber
            if self.robots:
                self._swap(self.robots, *self._build(self.robots))
        return self._transcriber

    def _call(self, method: str, *args, **kwargs):
        return self._worker.submit(lambda: getattr(self._open(), method)(*args, **kwargs)).result()

    def open(self) -> "Ears":
        self._worker.submit(self._open).result()
        return self

    # -- the robots' names ------------------------------------------------------------------
    def follow(self, names: Callable[[], tuple[str, ...]]) -> "Ears":
        """Keep the grammar's robot names those `names()` returns (read again every
        NAMES_POLL_S, on a thread of its own, until `close()`)."""
        self._names = names
        if self._follower is None:
            self._follower = threading.Thread(target=self._follow, name="teachbot-ears-names",
                                              daemon=True)
            self._follower.start()
        return self

    def _follow(self) -> None:
        while not self._stop.is_set():
            names = self.robots
            try:
                names = tuple(sorted(set(self._names())))
                if names != self.robots:
                    built = self._build(names)
                    if self._stop.is_set():
                        return
                    self._worker.submit(self._swap, names, *built).result()
            except RuntimeError:
                return  # the worker is shut down: the ears are closed
            except Exception as error:  # noqa: BLE001 - the old grammar goes on hearing
                warn(f"could not build the speech grammar for robots {', '.join(names)}: {error}")
                self.robots = names  # not tried again until the names change
            self._stop.wait(NAMES_POLL_S)

    def _build(self, names: tuple[str, ...]):
        """The grammar decoders for `names` (off the ears' thread: the utterances go on); none
        before the ears are opened (they open with `self.robots`) or without a grammar."""
        transcriber = self._transcriber
        if transcriber is None or not transcriber.recogniser.grammar_decoders:
            return None, []  # free decoding only: no grammar to name robots in
        decoders, missing, model = grammar_decoders(self.model, names,
                                                    transcriber.recogniser.leads_ms)
        for name, words in unheard_words(names, model).items():
            if name not in self._warned:
                self._warned.add(name)
                said = ", ".join(f"'{w}'" for w in words)
                warn(f"robot name '{name}' cannot be heard: the speech model has no "
                     f"word{'s' if len(words) > 1 else ''} {said}" if words else
                     f"robot name '{name}' cannot be heard: it has no words")
        return decoders, missing

    def _swap(self, names: tuple[str, ...], decoders, missing) -> None:
        """On the ears' thread, so between utterances: the grammar decoders for `names`."""
        self.robots = names
        if self._transcriber is None:
            return  # opened later, with these names
        if decoders is None:  # opened while they were built
            decoders, missing = self._build(names)
            if decoders is None:
                return
        recogniser = self._transcriber.recogniser
        recogniser.grammar_decoders, recogniser.missing_words = decoders, missing
        heard = [name for name in names if name not in self._warned]  # the others were warned of
        print(f"teachbot: the speech grammar hears the robot names "
              f"{printable(', '.join(heard)) if heard else '(none)'}", file=sys.stderr, flush=True)

    # -- utterances ---------------------------------------------------------------------------
    def hear_bytes(self, data: bytes, name: str):
        return self._call("hear_bytes", data, name=name)

    def hear_file(self, path):
        return self._call("hear_file", path)

    def hear_chunks(self, chunks, source: str, on_start=None):
        return self._call("hear_chunks", chunks, source=source, on_start=on_start)

    def close(self) -> None:
        self._stop.set()

        def shut():
            if self._transcriber is not None:
                self._transcriber.__exit__(None, None, None)
                self._transcriber = None

        try:
            self._worker.submit(shut).result()
        except RuntimeError:
            pass  # already closed
        self._worker.shutdown(wait=True)
        if self._follower is not None and self._follower is not threading.current_thread():
            self._follower.join(timeout=60)
