"""The daemon's ears: the voice path (VAD + Vosk, voice/transcriber.py) shared by its inputs."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor


class Ears:
    """The voice path (VAD + Vosk, voice/transcriber.py), opened on first use and shared by the
    inputs. Every utterance is recognised on one worker thread of its own: a Transcriber is one
    stream at a time (its decoders then run on their own threads, voice/recogniser.py)."""

    def __init__(self, model: str | None = None, vad=None, **options):
        """`options`: the Transcriber's other settings (e.g. `level=None`: no streaming gain)."""
        self.model = model
        self.vad = vad
        self.options = options
        self._transcriber = None
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="teachbot-ears")

    def _open(self):
        if self._transcriber is None:
            from voice.transcriber import Transcriber

            self._transcriber = Transcriber(self.model, vad=self.vad, **self.options).open()
        return self._transcriber

    def _call(self, method: str, *args, **kwargs):
        return self._worker.submit(lambda: getattr(self._open(), method)(*args, **kwargs)).result()

    def open(self) -> "Ears":
        self._worker.submit(self._open).result()
        return self

    def hear_bytes(self, data: bytes, name: str):
        return self._call("hear_bytes", data, name=name)

    def hear_file(self, path):
        return self._call("hear_file", path)

    def hear_chunks(self, chunks, source: str, on_start=None):
        return self._call("hear_chunks", chunks, source=source, on_start=on_start)

    def close(self) -> None:
        def shut():
            if self._transcriber is not None:
                self._transcriber.__exit__(None, None, None)
                self._transcriber = None

        try:
            self._worker.submit(shut).result()
        except RuntimeError:
            pass  # already closed
        self._worker.shutdown(wait=True)
