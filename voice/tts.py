"""Text to speech: the robot's voice for the Say primitive (§3.4) and the dialogue's replies
(§3.3, §3.5), the output end of the voice package (the paper's robot spoke through its own TTS).

The design card's TTS is pyttsx3 with its espeak driver (the espeak-ng engine). Each utterance
is rendered to a WAV file (22 050 Hz mono int16, espeak-ng's own format) with pyttsx3's
`save_to_file` + `runAndWait`, then played to the audio device through sounddevice (PortAudio),
resampled to the device's rate if it refuses 22 050 Hz. pyttsx3's own playback shells out to
`aplay`, which a PortAudio set-up need not have, so we never use `engine.say`.

pyttsx3 2.99's espeak driver needs two repairs, both made here, once, at the lowest level that
fixes them (`_patch_espeak_driver`, `_Pyttsx3Engine`):
- its synth callback writes the WAV on espeak's EVENT_MSG_TERMINATED and `break`s before it
  appends that callback's samples, so a build of espeak that delivers the last buffer together
  with that event loses it; the patch appends those samples first (espeak-ng 1.51 happens to send
  that event with no samples, so there the patch changes nothing, and the test checks the length
  against espeak-ng's own rendering either way);
- `runAndWait` returns after 10 ms, while espeak-ng (initialised in AUDIO_OUTPUT_RETRIEVAL mode)
  is still synthesising on its own thread: a long sentence's WAV does not exist yet. We wait for
  the driver's `finished-utterance` notification, which it sends after writing the file.
espeak-ng is initialised once per process and its synth callback is one C global, so there is
one pyttsx3 engine per process, kept alive (a collected engine's driver resets that callback),
used under one lock; `TextToSpeech` objects share it.

`Backend.ESPEAK_NG` renders with the espeak-ng command line instead (`espeak-ng -w FILE`): an
explicit fallback for a machine whose pyttsx3 does not work. Both play the same way.

Without an audio device, speaking does not fail: the first failure gives one warning and the
speaker goes on with WAV files only (`--say-to DIR`), or silently when there is no DIR.
"""

from __future__ import annotations

import ctypes
import logging
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import wave
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np

from voice.devices import devices as list_devices, portaudio
from voice.errors import AudioError, VoiceError

log = logging.getLogger(__name__)

ESPEAK = "espeak-ng"
VOICE = "en-us"
WORDS_PER_MINUTE = 160  # a little slower than espeak's default 175: clearer for Vosk and people
TTS_RATE_HZ = 22_050  # espeak-ng's output rate (pyttsx3's driver writes its WAVs at this rate)
LEAD_IN_S = 0.2  # silence played before each sentence: a new PulseAudio stream loses its first ~0.1 s
SYNTH_TIMEOUT_S = 30.0  # plus SYNTH_TIMEOUT_S_PER_CHAR per character: espeak-ng runs ~100x real time
SYNTH_TIMEOUT_S_PER_CHAR = 0.05


class Backend(StrEnum):
    """Which renderer makes the WAV (both use the espeak-ng engine and play through PortAudio)."""

    PYTTSX3 = "pyttsx3"  # the design card's choice, and the default
    ESPEAK_NG = "espeak-ng"  # the espeak-ng command line, an explicit fallback


class SpeechError(VoiceError):
    """Text-to-speech cannot run at all (no espeak-ng, no pyttsx3) or could not render a text."""


@dataclass(frozen=True)
class Utterance:
    """One sentence the robot said, and the WAV it was rendered to (if any)."""

    text: str
    wav: Path | None = None
    played: bool = False  # went to the audio device


def _slug(text: str, limit: int = 40) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:limit] or "say"


# --- pyttsx3 ---------------------------------------------------------------------------------

_patch_lock = threading.Lock()


def _patch_espeak_driver() -> None:
    """Repair pyttsx3's espeak driver in place (idempotent; must run before the engine exists,
    because the driver registers its bound `_onSynth` with espeak in `__init__`)."""
    from pyttsx3.drivers import _espeak
    from pyttsx3.drivers import espeak as driver

    with _patch_lock:
        if getattr(driver.EspeakDriver._onSynth, "teachbot_patched", False):
            return
        original = driver.EspeakDriver._onSynth

        def _onSynth(self, wav, numsamples, events):
            # pyttsx3 2.99 bug: on EVENT_MSG_TERMINATED the original writes the WAV and breaks
            # out of its event loop before `self._data_buffer += <this callback's samples>`, so
            # samples delivered with that event are lost. Append them first, then let the
            # original run with no samples of its own.
            if self._speaking and numsamples > 0 and _has_event(events, _espeak.EVENT_MSG_TERMINATED,
                                                                 _espeak.EVENT_LIST_TERMINATED):
                self._data_buffer += ctypes.string_at(wav, numsamples * ctypes.sizeof(ctypes.c_short))
                numsamples = 0
            return original(self, wav, numsamples, events)

        _onSynth.teachbot_patched = True
        _onSynth.original = original
        driver.EspeakDriver._onSynth = _onSynth
        # The driver prints "Audio saved to FILE" on stdout from espeak's thread, in the middle of
        # `teachbot run`'s step lines; send its prints to the debug log instead.
        driver.print = lambda *args, **kwargs: log.debug(" ".join(map(str, args)))


def _has_event(events, wanted: int, end: int) -> bool:
    i = 0
    while events[i].type != end:
        if events[i].type == wanted:
            return True
        i += 1
    return False


class _Pyttsx3Engine:
    """The process's one pyttsx3 espeak engine (see the module docstring), created on first use."""

    _lock = threading.Lock()
    _engine = None
    _finished = threading.Event()

    @classmethod
    def render(cls, text: str, path: Path) -> None:
        with cls._lock:
            engine = cls._open()
            cls._finished.clear()
            engine.save_to_file(text, str(path))
            engine.runAndWait()  # returns before espeak-ng has finished: wait for the driver
            timeout_s = SYNTH_TIMEOUT_S + SYNTH_TIMEOUT_S_PER_CHAR * len(text)
            if not cls._finished.wait(timeout_s) or not path.exists():
                raise SpeechError(f"pyttsx3 did not render {text!r} within {timeout_s:.0f} s")

    @classmethod
    def _open(cls):
        if cls._engine is None:
            import pyttsx3

            _patch_espeak_driver()
            try:
                engine = pyttsx3.init("espeak")
            except (OSError, RuntimeError) as error:  # libespeak-ng missing or broken
                raise SpeechError(f"pyttsx3 cannot start espeak-ng ({error}); "
                                  f"install espeak-ng, or use the espeak-ng backend") from error
            # Voice first, then rate: setting the voice afterwards would reset espeak's rate.
            engine.setProperty("voice", VOICE)
            engine.setProperty("rate", WORDS_PER_MINUTE)
            engine.connect("finished-utterance", lambda **_: cls._finished.set())
            cls._engine = engine  # a strong reference: pyttsx3 only keeps a weak one
        return cls._engine


def _render_espeak_ng(text: str, path: Path) -> None:
    result = subprocess.run([ESPEAK, "-v", VOICE, "-s", str(WORDS_PER_MINUTE), "-w", str(path),
                             "--", text], capture_output=True, text=True, timeout=120)
    if result.returncode != 0:
        raise SpeechError(f"espeak-ng could not render {text!r}: {result.stderr.strip()}")


# --- playback --------------------------------------------------------------------------------

_playback_lock = threading.Lock()  # one loudspeaker; sounddevice.play's stream is a global too



def output_devices() -> list[dict]:
    """The output devices PortAudio sees: index, name, channels, default rate."""
    return list_devices("output")


def resolve_output_device(device: str | int | None) -> int:
    """A PortAudio output device index from an index, (part of) a name, or None: the default."""
    sd = portaudio()
    if device is None:
        index = sd.default.device[1]
        if index is None or index < 0:
            names = ", ".join(d["name"] for d in output_devices()) or "none"
            raise AudioError(f"no default output device; output devices: {names}")
        return int(index)
    if isinstance(device, int) or str(device).isdigit():
        return int(device)
    devices = output_devices()
    match = ([d for d in devices if d["name"] == device]
             or [d for d in devices if str(device).lower() in d["name"].lower()])
    if not match:
        names = ", ".join(f"{d['index']}: {d['name']}" for d in devices) or "none"
        raise AudioError(f"no output device matches {device!r}; output devices: {names}")
    return match[0]["index"]


def read_wav(path: Path) -> tuple[np.ndarray, int]:
    """int16 mono samples and their rate from a 16-bit mono WAV (what both renderers write)."""
    with wave.open(str(path)) as wav:
        if wav.getsampwidth() != 2 or wav.getnchannels() != 1:
            raise AudioError(f"{path}: expected 16-bit mono, got {wav.getsampwidth() * 8}-bit "
                             f"{wav.getnchannels()} channels")
        return np.frombuffer(wav.readframes(wav.getnframes()), dtype=np.int16), wav.getframerate()


def play_wav(path: Path, device: str | int | None = None) -> None:
    """Play a WAV to an output device through PortAudio, blocking until it has been played; at
    the file's rate, or resampled to the device's default rate if the device refuses it; after
    LEAD_IN_S of silence, so the stream's start-up does not swallow the first syllable."""
    from voice.chunks import Resampler

    sd = portaudio()
    samples, rate_hz = read_wav(path)
    data = samples.astype(np.float32) / 32768.0
    try:
        index = resolve_output_device(device)
        try:
            sd.check_output_settings(index, channels=1, dtype="float32", samplerate=rate_hz)
        except sd.PortAudioError:
            device_rate_hz = int(sd.query_devices(index, "output")["default_samplerate"])
            sd.check_output_settings(index, channels=1, dtype="float32", samplerate=device_rate_hz)
            resampler = Resampler(rate_hz, device_rate_hz)
            data = np.concatenate([resampler.process(data), resampler.flush()])
            rate_hz = device_rate_hz
        data = np.concatenate([np.zeros(int(LEAD_IN_S * rate_hz), np.float32), data])
        with _playback_lock:
            sd.play(data, rate_hz, device=index)
            sd.wait()
    except (sd.PortAudioError, ValueError) as error:  # ValueError: no such device index
        raise AudioError(f"cannot play to output device {device!r}: {error}") from error


# --- the speaker -----------------------------------------------------------------------------


class TextToSpeech:
    """The real speaker: pyttsx3 (default) or the espeak-ng command line renders each sentence to
    a WAV, which is kept in `say_to` (if given, as NNN-slug.wav) and played to the audio device.

    device: True (or None) plays to the default output device; a name (or part of one) or an
    index plays to that PortAudio output device; False never plays (`--no-speaker`). The first
    playback failure warns once through `warn` and turns the device off for good.
    """

    def __init__(self, say_to: Path | None = None, device: bool | str | int | None = True,
                 backend: str = Backend.PYTTSX3, warn=None):
        try:
            self.backend = Backend(backend)
        except ValueError:
            raise SpeechError(f"unknown TTS backend {backend!r}; choose one of: "
                              + ", ".join(b.value for b in Backend)) from None
        if self.backend is Backend.ESPEAK_NG and shutil.which(ESPEAK) is None:
            raise SpeechError("espeak-ng is not installed (apt-get install espeak-ng)")
        if self.backend is Backend.PYTTSX3:
            try:
                import pyttsx3  # noqa: F401  (the engine itself starts on the first sentence)
            except ImportError as error:
                raise SpeechError(f"pyttsx3 is not installed ({error}); pip install pyttsx3, "
                                  f"or use the espeak-ng backend") from error
        self.say_to = Path(say_to) if say_to else None
        self.device = device
        self._count = 0
        self._lock = threading.Lock()  # the daemon speaks from several threads
        self._warn = warn or (lambda message: print(f"teachbot: warning: {message}", file=sys.stderr))
        if self.say_to:
            self.say_to.mkdir(parents=True, exist_ok=True)

    @property
    def speaks_aloud(self) -> bool:
        return self.device is not False

    def say(self, text: str) -> Utterance:
        """Render `text`, keep its WAV in `say_to`, play it; blocks until played. Raises
        SpeechError only if the text cannot be rendered at all, never for a missing device."""
        with self._lock:
            self._count += 1
            wav = None
            if self.say_to is not None:
                wav = self.say_to / f"{self._count:03d}-{_slug(text)}.wav"
            if wav is None and not self.speaks_aloud:
                return Utterance(text)
            with tempfile.TemporaryDirectory(prefix="teachbot-tts-") as scratch:
                rendered = Path(scratch) / "say.wav"
                self.render(text, rendered)
                played = self.speaks_aloud and self._play(rendered)
                if wav is not None:
                    shutil.move(rendered, wav)  # whole files only: never a half-written WAV
            return Utterance(text, wav, played)

    def render(self, text: str, path: Path) -> None:
        """Render `text` to the WAV file `path` (22 050 Hz mono int16) with this backend."""
        if self.backend is Backend.PYTTSX3:
            _Pyttsx3Engine.render(text, Path(path))
        else:
            _render_espeak_ng(text, Path(path))

    def _play(self, wav: Path) -> bool:
        try:
            play_wav(wav, None if self.device is True or self.device is None else self.device)
            return True
        except AudioError as error:
            self.device = False
            self._warn(f"no audio device for speech ({error}); " +
                       ("going on with WAV files only" if self.say_to else
                        "going on silently (use --say-to DIR for WAV files)"))
            return False
