"""Text to speech: the robot's voice for the Say primitive (§3.4) and the dialogue's replies
(§3.3, §3.5), the output end of the voice package (the paper's robot spoke through its own TTS).

The TTS is pyttsx3 with its espeak driver (the espeak-ng engine). Each sentence is
rendered to a WAV (22 050 Hz mono int16, espeak-ng's own format), checked, and played to the
audio device through sounddevice (PortAudio), resampled to the device's rate if it refuses
22 050 Hz. pyttsx3's own playback shells out to `aplay`, which a PortAudio set-up need not have.

The renderer writes its WAV into an anonymous file of ours (`tempfile.TemporaryFile`, which has
no name on Linux), inherited as /dev/fd/N; we read it back into memory. So a sentence leaves
nothing on disk however its process ends (SIGTERM and SIGKILL run no clean-up), and the only
WAVs written under a name are the ones kept in `say_to`.

Rendering is synchronous and starts from a fresh engine for every sentence. pyttsx3's Engine
drives espeak-ng asynchronously (AUDIO_OUTPUT_RETRIEVAL): the voice, the rate and the text are
queued to espeak-ng's own thread, `runAndWait` may return before the WAV exists, the driver's
`stop()` calls `espeak_Cancel` whenever that thread is busy, which drops queued rate changes and
texts and restores the parameters of the last sentence, and the WAV is written from espeak's
thread into whatever file was asked for last. So we do not use the Engine: `Backend.PYTTSX3`
(the default) runs voice/synthesiser.py, a process that drives pyttsx3's espeak-ng binding in
espeak-ng's synchronous mode, one per sentence (its WAV is bit for bit the espeak-ng command
line's); `Backend.ESPEAK_NG` runs the espeak-ng command line (`espeak-ng -w FILE`) itself, for a
machine without pyttsx3. Either way the renderer is a child process with a timeout: a crash or a
hang of the engine costs one attempt, never the speaker.

Any text can be said: `speakable()` makes what goes to the engine valid UTF-8 without control
characters, and at most MAX_SPOKEN_CHARS long. Every rendered WAV is checked (rate, format,
not empty) before it is used; a failed or bad rendering is tried once more, then it is a
SpeechError, the only exception `say()` and `render()` raise.

Without an audio device, speaking does not fail: the first failure gives one warning and the
speaker goes on with WAV files only (`--say-to DIR`), or silently when there is no DIR. Files in
DIR are numbered NNN-slug.wav after the highest number already there, and never overwritten.
"""

from __future__ import annotations

import io
import os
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
from api.errors import AudioError, SpeechError

ESPEAK = "espeak-ng"
VOICE = "en-us"
WORDS_PER_MINUTE = 160  # a little slower than espeak's default 175: clearer for Vosk and people
TTS_RATE_HZ = 22_050  # espeak-ng's output rate; a WAV at any other rate is a bad rendering
LEAD_IN_S = 0.2  # silence played before each sentence: a new PulseAudio stream loses its first ~0.1 s
SYNTH_TIMEOUT_S = 30.0  # plus SYNTH_TIMEOUT_S_PER_CHAR per character: espeak-ng runs ~100x real time
SYNTH_TIMEOUT_S_PER_CHAR = 0.05
RENDER_ATTEMPTS = 2  # a failed or bad rendering is tried once more
MAX_SPOKEN_CHARS = 2000  # about two minutes of speech; a longer text is cut at a word boundary
REPO = Path(__file__).resolve().parent.parent


class Backend(StrEnum):
    """Which renderer makes the WAV (both use the espeak-ng engine and play through PortAudio)."""

    PYTTSX3 = "pyttsx3"  # the default
    ESPEAK_NG = "espeak-ng"  # the espeak-ng command line, for a machine without pyttsx3


@dataclass(frozen=True)
class Spoken:
    """One sentence the robot said, and the WAV it was rendered to (if any)."""

    text: str
    wav: Path | None = None
    played: bool = False  # went to the audio device


def _slug(text: str, limit: int = 40) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:limit] or "say"


# Terminal escape sequences (CSI "ESC [ ... letter", OSC "ESC ] ... BEL", and two-character ones).
_ESCAPES = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)?|[@-_])?")
_UNSPEAKABLE = re.compile(r"[\x00-\x1f\x7f-\x9f\ud800-\udfff]+")


def speakable(text: object) -> str:
    """What goes to the engine for `text`: escape sequences dropped; control characters and lone
    surrogates (which are not UTF-8) replaced by a space; runs of spaces made one; cut at the
    last word boundary before MAX_SPOKEN_CHARS."""
    if not isinstance(text, str):
        raise SpeechError(f"can only say text, not {type(text).__name__}")
    text = " ".join(_UNSPEAKABLE.sub(" ", _ESCAPES.sub("", text)).split())
    if len(text) > MAX_SPOKEN_CHARS:
        cut = text.rfind(" ", 0, MAX_SPOKEN_CHARS + 1)
        text = text[:cut if cut > 0 else MAX_SPOKEN_CHARS]
    return text


# --- rendering -------------------------------------------------------------------------------


def _command(backend: Backend, text: str, path: Path) -> tuple[list[str], bytes | None]:
    """The renderer process for one sentence: its argv, and what it reads on stdin."""
    if backend is Backend.PYTTSX3:
        return ([sys.executable, "-m", "voice.synthesiser", VOICE, str(WORDS_PER_MINUTE), str(path)],
                text.encode("utf-8"))
    return [ESPEAK, "-v", VOICE, "-s", str(WORDS_PER_MINUTE), "-w", str(path), "--", text], None


def _render_once(backend: Backend, text: str) -> bytes:
    """One attempt: run the renderer and check its WAV; the WAV file's bytes, or SpeechError
    saying what was wrong."""
    timeout_s = SYNTH_TIMEOUT_S + SYNTH_TIMEOUT_S_PER_CHAR * len(text)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    try:
        # Linux: opening /dev/fd/N opens the anonymous file afresh (its own offset, truncated),
        # so the renderer can seek in it to finish the WAV header, as in a named file.
        with tempfile.TemporaryFile() as out:
            argv, stdin = _command(backend, text, Path(f"/dev/fd/{out.fileno()}"))
            try:
                result = subprocess.run(argv, input=stdin, capture_output=True, timeout=timeout_s,
                                        env=env, pass_fds=(out.fileno(),))
            except subprocess.TimeoutExpired:
                raise SpeechError(f"{backend} did not finish within {timeout_s:.0f} s") from None
            out.seek(0)
            data = out.read()
    except OSError as error:
        raise SpeechError(f"cannot start {backend} ({error})") from None
    if result.returncode != 0:
        reason = result.stderr.decode("utf-8", "replace").strip()[-300:] or f"exit status {result.returncode}"
        raise SpeechError(f"{backend} failed: {reason}")
    check_rendered(io.BytesIO(data))
    return data


def check_rendered(wav_file: Path | io.BytesIO) -> int:
    """The frames of a rendered WAV (a path, or the file's bytes in a BytesIO), or SpeechError
    unless it is mono int16 at TTS_RATE_HZ and holds at least one sample."""
    try:
        with wave.open(_wave_source(wav_file)) as wav:
            shape = (wav.getframerate(), wav.getnchannels(), wav.getsampwidth())
            frames = wav.getnframes()
    except (OSError, EOFError, wave.Error) as error:
        raise SpeechError(f"the rendered WAV is unreadable ({error})") from None
    if shape != (TTS_RATE_HZ, 1, 2):
        raise SpeechError(f"the rendered WAV is {shape[0]} Hz, {shape[1]} channel(s), "
                          f"{shape[2] * 8}-bit; expected {TTS_RATE_HZ} Hz mono 16-bit")
    if frames == 0:
        raise SpeechError("the rendered WAV is empty")
    return frames


_render_lock = threading.Lock()  # one renderer at a time: two would only share the CPU


def _wave_source(wav_file: Path | io.BytesIO) -> str | io.BytesIO:
    return wav_file if isinstance(wav_file, io.BytesIO) else str(wav_file)


def render_to_bytes(text: str, backend: Backend = Backend.PYTTSX3) -> bytes:
    """The WAV file (its bytes) of speakable(`text`), trying once more after a failed or bad
    attempt; SpeechError (naming the text and each attempt's fault) when both fail."""
    spoken = speakable(text)
    faults = []
    with _render_lock:
        for _ in range(RENDER_ATTEMPTS):
            try:
                return _render_once(backend, spoken)
            except SpeechError as error:
                faults.append(str(error))
    shown = spoken if len(spoken) <= 60 else spoken[:57] + "..."
    raise SpeechError(f"cannot render {shown!r}: " + "; then ".join(faults))


def render_wav(text: str, path: Path, backend: Backend = Backend.PYTTSX3) -> None:
    """Render speakable(`text`) to the WAV file `path` (as `render_to_bytes`)."""
    data = render_to_bytes(text, backend)
    try:
        Path(path).write_bytes(data)
    except OSError as error:
        raise SpeechError(f"cannot write the rendered WAV {path} ({error})") from None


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


def read_wav(wav_file: Path | io.BytesIO) -> tuple[np.ndarray, int]:
    """int16 mono samples and their rate from a 16-bit mono WAV (what both renderers write): a
    path, or the file's bytes in a BytesIO."""
    with wave.open(_wave_source(wav_file)) as wav:
        if wav.getsampwidth() != 2 or wav.getnchannels() != 1:
            where = "the WAV" if isinstance(wav_file, io.BytesIO) else str(wav_file)
            raise AudioError(f"{where}: expected 16-bit mono, got {wav.getsampwidth() * 8}-bit "
                             f"{wav.getnchannels()} channels")
        return np.frombuffer(wav.readframes(wav.getnframes()), dtype=np.int16), wav.getframerate()


def play_wav(wav_file: Path | io.BytesIO, device: str | int | None = None) -> None:
    """Play a WAV (a path, or the file's bytes in a BytesIO) to an output device through
    PortAudio, blocking until it has been played; at the file's rate, or resampled to the
    device's default rate if the device refuses it; after LEAD_IN_S of silence, so the stream's
    start-up does not swallow the first syllable."""
    from voice.chunks import Resampler

    sd = portaudio()
    samples, rate_hz = read_wav(wav_file)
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
    except (sd.PortAudioError, ValueError, RuntimeError, OSError) as error:  # ValueError: no such index
        raise AudioError(f"cannot play to output device {device!r}: {error}") from error


# --- the speaker -----------------------------------------------------------------------------


class TextToSpeech:
    """The real speaker: pyttsx3's espeak-ng binding (default) or the espeak-ng command line
    renders each sentence to a WAV in memory, which is kept in `say_to` (if given, as
    NNN-slug.wav) and played to the audio device.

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
                import pyttsx3  # noqa: F401  (its espeak-ng binding is loaded by the renderer process)
            except ImportError as error:
                raise SpeechError(f"pyttsx3 is not installed ({error}); pip install pyttsx3, "
                                  f"or use the espeak-ng backend") from error
        self.say_to = Path(say_to) if say_to else None
        self.device = device
        self._lock = threading.Lock()  # the daemon speaks from several threads
        self._warn = warn or (lambda message: print(f"teachbot: warning: {message}", file=sys.stderr))
        if self.say_to:
            try:
                self.say_to.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise SpeechError(f"cannot make the folder for spoken WAVs {self.say_to} ({error})") from None

    @property
    def speaks_aloud(self) -> bool:
        return self.device is not False

    def say(self, text: str) -> Spoken:
        """Render `text`, keep its WAV in `say_to`, play it; blocks until played. Raises
        SpeechError (and nothing else) only if the text cannot be rendered or kept, never for a
        missing device. A text with nothing to say (empty, only spaces) is said silently."""
        with self._lock:
            if not speakable(text) or (self.say_to is None and not self.speaks_aloud):
                return Spoken(text)
            try:
                rendered = render_to_bytes(text, self.backend)
                played = self.speaks_aloud and self._play(rendered)
                wav = self._keep(rendered, text) if self.say_to is not None else None
            except SpeechError:
                raise
            except Exception as error:  # a fault of ours must not kill the caller's thread either
                raise SpeechError(f"cannot say {text[:60]!r}: {type(error).__name__}: {error}") from error
            return Spoken(text, wav, played)

    def render(self, text: str, path: Path) -> None:
        """Render `text` to the WAV file `path` (22 050 Hz mono int16) with this backend."""
        render_wav(text, Path(path), self.backend)

    def _keep(self, rendered: bytes, text: str) -> Path:
        """Write a rendered WAV into say_to under the next free NNN-slug.wav: after the highest
        number there, never over an existing file (a name is taken with an exclusive link or
        create), and whole (a reader never sees half a WAV under that name)."""
        slug = _slug(speakable(text))
        try:
            handle, name = tempfile.mkstemp(prefix=".tts-", suffix=".part", dir=self.say_to)
            part = Path(name)
            try:
                with os.fdopen(handle, "wb") as out:
                    out.write(rendered)
                number = _highest_number(self.say_to)
                while True:
                    number += 1
                    wav = self.say_to / f"{number:03d}-{slug}.wav"
                    try:
                        os.link(part, wav)  # fails if the name exists: nothing is overwritten
                        return wav
                    except FileExistsError:
                        continue
                    except OSError:  # no hard links on this file system: reserve, then replace
                        try:
                            os.close(os.open(wav, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
                        except FileExistsError:
                            continue
                        os.replace(part, wav)
                        return wav
            finally:
                part.unlink(missing_ok=True)
        except OSError as error:
            raise SpeechError(f"cannot keep the spoken WAV in {self.say_to} ({error})") from None

    def _play(self, wav: bytes) -> bool:
        try:
            play_wav(io.BytesIO(wav), None if self.device is True or self.device is None else self.device)
            return True
        except AudioError as error:
            self.device = False
            self._warn(f"no audio device for speech ({error}); " +
                       ("going on with WAV files only" if self.say_to else
                        "going on silently (use --say-to DIR for WAV files)"))
            return False


_NUMBERED = re.compile(r"^(\d{3,})-.*\.wav$")


def _highest_number(folder: Path) -> int:
    """The highest NNN of the NNN-*.wav files in `folder` (0 when there are none)."""
    return max((int(m.group(1)) for m in map(_NUMBERED.match, os.listdir(folder)) if m), default=0)
