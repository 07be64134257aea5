"""The synthesiser process: one sentence to one WAV file with pyttsx3's binding to the espeak-ng
library (`pyttsx3.drivers._espeak`), in espeak-ng's synchronous mode, then it exits.

voice/tts.py starts one per sentence (`python -m voice.synthesiser VOICE WPM OUT.wav`, the text
on stdin as UTF-8), so each sentence starts from the same fresh engine: espeak-ng keeps state
from one sentence to the next (the same text comes out up to 0.1 s longer after some others) and
cannot be re-initialised inside a process, and a crash or a hang of the engine ends only this
process. Synchronous mode renders on this thread: the voice and rate are set before the text is
spoken, and the WAV is whole when the process exits. Exit status 0, or 1 with the reason on stderr.
"""

from __future__ import annotations

import ctypes
import sys
import wave

INITIALIZE_DONT_EXIT = 0x8000  # espeak-ng returns an error instead of calling exit()
BUFFER_MS = 1000


def render(text: str, voice: str, words_per_minute: int, path: str) -> int:
    """Render `text` to the WAV `path` (mono int16 at espeak-ng's rate); returns its frames."""
    from pyttsx3.drivers import _espeak as espeak

    rate_hz = espeak.Initialize(espeak.AUDIO_OUTPUT_SYNCHRONOUS, BUFFER_MS, None, INITIALIZE_DONT_EXIT)
    if rate_hz <= 0:
        raise RuntimeError(f"espeak-ng could not start (status {rate_hz})")
    samples: list[bytes] = []

    def collect(wav, count, events) -> int:
        if count > 0:
            samples.append(ctypes.string_at(wav, count * ctypes.sizeof(ctypes.c_short)))
        return 0  # go on

    espeak.SetSynthCallback(collect)
    for what, status in (("voice", espeak.SetVoiceByName(voice.encode("ascii"))),
                         ("rate", espeak.SetParameter(espeak.RATE, words_per_minute, 0)),
                         ("text", espeak.Synth(text.encode("utf-8"),
                                               flags=espeak.CHARS_UTF8 | espeak.ENDPAUSE))):
        if status != espeak.EE_OK:
            raise RuntimeError(f"espeak-ng refused the {what} (status {status})")
    data = b"".join(samples)
    with wave.open(path, "wb") as out:
        out.setnchannels(1)
        out.setsampwidth(2)
        out.setframerate(rate_hz)
        out.writeframes(data)
    return len(data) // 2


def main(argv: list[str]) -> int:
    if len(argv) != 3 or not argv[1].isdigit():
        print("usage: python -m voice.synthesiser VOICE WORDS_PER_MINUTE OUT.wav < text", file=sys.stderr)
        return 2
    try:
        render(sys.stdin.buffer.read().decode("utf-8"), argv[0], int(argv[1]), argv[2])
    except Exception as error:  # the parent turns this into a SpeechError
        print(f"{type(error).__name__}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
