"""voice/tts.py for real: pyttsx3 (espeak-ng) renders whole sentences (the length matches
espeak-ng's own rendering, Vosk with the real model hears every word back), several in a row
through the one process-wide engine, the repaired driver callback keeps the last buffer, a
missing audio device warns once and goes on WAV-only, and playback goes through PortAudio into a
PulseAudio null sink of the test's own (started and stopped by pid), where Vosk hears it again."""

from __future__ import annotations

import ctypes
import json
import re
import subprocess
import sys
import threading
import time
import wave
from pathlib import Path

import numpy as np
import pytest

from voice.tts import LEAD_IN_S, TTS_RATE_HZ, VOICE, WORDS_PER_MINUTE, Backend, TextToSpeech, play_wav
from voice_fixtures import REPO, virtual_microphone

SENTENCES = [  # what the robot says (§3.4, §3.5), chosen among those the small model hears well
    "I would like to order a cup of coffee",
    "What should I do next?",
    "Please give me a new command to replace this with.",
    "Hello, I am the robot. What can I do for you?",
]


def seconds(path: Path) -> float:
    with wave.open(str(path)) as wav:
        return wav.getnframes() / wav.getframerate()


def espeak_ng_seconds(text: str, tmp_path: Path) -> float:
    reference = tmp_path / "reference.wav"
    subprocess.run(["espeak-ng", "-v", VOICE, "-s", str(WORDS_PER_MINUTE), "-w", str(reference),
                    "--", text], check=True, capture_output=True)
    return seconds(reference)


def transcribe(path: Path) -> str:
    import vosk

    from voice.model import load_model

    with wave.open(str(path)) as wav:
        recogniser = vosk.KaldiRecognizer(load_model(), wav.getframerate())
        recogniser.AcceptWaveform(wav.readframes(wav.getnframes()))
    return json.loads(recogniser.FinalResult())["text"]


# The same engine through its library and its command line differs by up to ~3 % (a longer end
# pause after some questions); a lost last buffer would be up to 1 s (pyttsx3 asks espeak-ng for
# 1000 ms buffers).
LENGTH_TOLERANCE = 0.05


def heard_whole(path: Path, text: str) -> bool:
    """Vosk heard the sentence's last word (what a dropped last buffer loses) and all its other
    words but at most one (the small model hears the opening "I" as "the")."""
    heard, words = transcribe(path).split(), re.sub(r"[^a-z ]", "", text.lower()).split()
    return heard[-1:] == words[-1:] and len(set(words) - set(heard)) <= 1


def test_pyttsx3_renders_whole_sentences_in_a_row_that_vosk_hears_back(tmp_path):
    tts = TextToSpeech(tmp_path / "said", device=False)
    assert tts.backend is Backend.PYTTSX3  # the design card's default
    spoken = [tts.say(text) for text in SENTENCES]
    assert [u.wav.name[:4] for u in spoken] == ["001-", "002-", "003-", "004-"]
    for text, utterance in zip(SENTENCES, spoken):
        assert not utterance.played
        with wave.open(str(utterance.wav)) as wav:
            assert (wav.getframerate(), wav.getnchannels(), wav.getsampwidth()) == (TTS_RATE_HZ, 1, 2)
        assert seconds(utterance.wav) == pytest.approx(espeak_ng_seconds(text, tmp_path), rel=LENGTH_TOLERANCE)
        assert heard_whole(utterance.wav, text), transcribe(utterance.wav)


def test_a_long_text_is_waited_for(tmp_path):
    # runAndWait returns before espeak-ng's own thread has finished a long text; say() must not.
    text = "I would like to order a cup of coffee. " * 8
    utterance = TextToSpeech(tmp_path, device=False).say(text)
    assert seconds(utterance.wav) == pytest.approx(espeak_ng_seconds(text, tmp_path), rel=LENGTH_TOLERANCE)


def test_speakers_on_several_threads_share_the_engine(tmp_path):
    speakers = [TextToSpeech(tmp_path / f"s{i}", device=False) for i in range(2)]
    results: dict[int, list] = {0: [], 1: []}

    def talk(i):
        for text in SENTENCES[:2]:
            results[i].append(speakers[i].say(text))

    threads = [threading.Thread(target=talk, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    for i in range(2):
        assert len(results[i]) == 2
        assert all(heard_whole(u.wav, t) for u, t in zip(results[i], SENTENCES)), results[i]


def test_the_espeak_ng_fallback_renders_the_same_length(tmp_path):
    text = SENTENCES[0]
    utterance = TextToSpeech(tmp_path, device=False, backend="espeak-ng").say(text)
    assert seconds(utterance.wav) == pytest.approx(espeak_ng_seconds(text, tmp_path), rel=LENGTH_TOLERANCE)


class _DriverState:
    """What pyttsx3's EspeakDriver._onSynth reads and writes, for calling it on a made-up buffer."""

    def __init__(self, save_file: Path):
        self._speaking, self._text_to_say, self._data_buffer = True, "x", b""
        self._save_file = str(save_file)
        self._proxy = self

    def notify(self, *args, **kwargs):
        pass

    def setBusy(self, busy):
        pass

    def endLoop(self):
        pass


def test_the_patched_callback_keeps_samples_that_come_with_the_end_event(tmp_path):
    # espeak-ng 1.51 sends EVENT_MSG_TERMINATED with no samples, so the real engine never shows
    # the bug; this drives the driver's callback directly with samples plus that event.
    from pyttsx3.drivers import _espeak
    from pyttsx3.drivers import espeak as driver

    from voice.tts import _patch_espeak_driver

    _patch_espeak_driver()
    samples = (ctypes.c_short * 300)(*range(300))
    events = (_espeak.EVENT * 2)()
    events[0].type, events[1].type = _espeak.EVENT_MSG_TERMINATED, _espeak.EVENT_LIST_TERMINATED

    patched = driver.EspeakDriver._onSynth
    kept = tmp_path / "patched.wav"
    patched(_DriverState(kept), samples, 300, events)
    lost = tmp_path / "original.wav"
    patched.original(_DriverState(lost), samples, 300, events)
    with wave.open(str(kept)) as wav:
        assert np.array_equal(np.frombuffer(wav.readframes(1000), np.int16), np.arange(300))
    with wave.open(str(lost)) as wav:
        assert wav.getnframes() == 0  # pyttsx3's own callback drops them
    _patch_espeak_driver()  # applying it again does not wrap the wrapper
    assert driver.EspeakDriver._onSynth is patched


def test_no_such_device_warns_once_and_goes_on_with_wav_files(tmp_path):
    warnings = []
    tts = TextToSpeech(tmp_path, device="teachbot-no-such-device", warn=warnings.append)
    first, second = tts.say("hello"), tts.say("go forward")
    assert not first.played and not second.played
    assert first.wav.exists() and second.wav.exists()
    assert len(warnings) == 1 and "WAV files only" in warnings[0], warnings
    assert "teachbot-no-such-device" in warnings[0]


def test_no_device_and_no_dir_is_silent_after_one_warning(tmp_path):
    warnings = []
    tts = TextToSpeech(None, device="teachbot-no-such-device", warn=warnings.append)
    assert [tts.say("hello").wav, tts.say("hi").wav] == [None, None]
    assert len(warnings) == 1 and "silently" in warnings[0]


def test_a_device_that_refuses_the_tts_rate_gets_resampled_audio(tmp_path, monkeypatch):
    # Narrow unit test of the rate fallback (the null sink below accepts 22 050 Hz as it is).
    import sounddevice as sd

    wav = TextToSpeech(tmp_path, device=False).say("hello").wav
    played = []

    def check(device, channels, dtype, samplerate):
        if samplerate != 48000:
            raise sd.PortAudioError("Invalid sample rate")

    monkeypatch.setattr(sd, "check_output_settings", check)
    monkeypatch.setattr(sd, "query_devices", lambda *a, **k: {"default_samplerate": 48000.0})
    monkeypatch.setattr(sd, "play", lambda data, rate, device: played.append((len(data), rate, device)))
    monkeypatch.setattr(sd, "wait", lambda: None)
    play_wav(wav, 7)
    (frames, rate, device), = played
    assert (rate, device) == (48000, 7)
    assert frames == pytest.approx((seconds(wav) + LEAD_IN_S) * 48000, abs=48)


PLAY = """
import sys
from voice.tts import TextToSpeech
warnings = []
tts = TextToSpeech(None, device=sys.argv[1], warn=warnings.append)
print(all(tts.say(text).played for text in sys.argv[2:]), warnings)
"""


@pytest.mark.usefixtures("pulseaudio")
def test_playback_through_portaudio_into_a_null_sink_is_heard_by_vosk(tmp_path):
    recording = tmp_path / "sink.wav"
    texts = SENTENCES[:2]
    with virtual_microphone() as env:
        recorder = subprocess.Popen(["parecord", "--device=vmic.monitor", "--channels=1",
                                     f"--rate={TTS_RATE_HZ}", "--format=s16le", "--file-format=wav",
                                     str(recording)], env=env)
        try:
            # A fresh interpreter: PortAudio lists the `pulse` device only if the server was up
            # when it started.
            player = subprocess.run([sys.executable, "-c", PLAY, "pulse", *texts], cwd=REPO, env=env,
                                    capture_output=True, text=True, timeout=60)
        finally:
            time.sleep(0.5)  # what is still in the server's buffers reaches the recorder
            recorder.terminate()
            recorder.wait(timeout=10)
    assert player.returncode == 0, player.stderr
    assert player.stdout.strip() == "True []", player.stdout + player.stderr
    assert heard_whole(recording, " ".join(texts)), transcribe(recording)
