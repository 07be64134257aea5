"""voice/tts.py for real: pyttsx3's espeak-ng binding renders whole sentences (the length matches
espeak-ng's own rendering, Vosk with the real model hears every word back), several in a row and
on several threads, the same samples for the same text every time even on a busy machine; any
text at all is said or refused with a SpeechError, and an engine that crashes, hangs or writes a
bad WAV costs one attempt; --say-to numbering goes on after the files already there and never
overwrites one; a missing audio device warns once and goes on WAV-only, and playback goes
through PortAudio into a PulseAudio null sink of the test's own (started and stopped by pid),
where Vosk hears it again."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import wave
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from voice.tts import (LEAD_IN_S, MAX_SPOKEN_CHARS, TTS_RATE_HZ, VOICE, WORDS_PER_MINUTE, Backend,
                       SpeechError, TextToSpeech, Spoken, play_wav)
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
    assert tts.backend is Backend.PYTTSX3  # the default
    spoken = [tts.say(text) for text in SENTENCES]
    assert [u.wav.name[:4] for u in spoken] == ["001-", "002-", "003-", "004-"]
    for text, utterance in zip(SENTENCES, spoken):
        assert not utterance.played
        with wave.open(str(utterance.wav)) as wav:
            assert (wav.getframerate(), wav.getnchannels(), wav.getsampwidth()) == (TTS_RATE_HZ, 1, 2)
        assert seconds(utterance.wav) == pytest.approx(espeak_ng_seconds(text, tmp_path), rel=LENGTH_TOLERANCE)
        assert heard_whole(utterance.wav, text), transcribe(utterance.wav)


def test_a_long_text_is_waited_for(tmp_path):
    # A long text takes the renderer a while: its WAV is whole when say() returns.
    text = "I would like to order a cup of coffee. " * 8
    utterance = TextToSpeech(tmp_path, device=False).say(text)
    assert seconds(utterance.wav) == pytest.approx(espeak_ng_seconds(text, tmp_path), rel=LENGTH_TOLERANCE)


def test_speakers_on_several_threads_each_get_their_own_sentences(tmp_path):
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


# --- determinism under load ------------------------------------------------------------------

def samples(path: Path) -> np.ndarray:
    with wave.open(str(path)) as wav:
        assert (wav.getframerate(), wav.getnchannels(), wav.getsampwidth()) == (TTS_RATE_HZ, 1, 2)
        return np.frombuffer(wav.readframes(wav.getnframes()), np.int16)


BUSY = "while True: pass"


@pytest.mark.integration
def test_renders_on_a_busy_machine_are_whole_at_the_right_rate_and_the_same_every_time(tmp_path):
    # One espeak-ng engine that says sentence after sentence carries state from one to the next
    # ("hello" is 11 % longer after "I stopped."); a fresh engine per sentence says the same text
    # as the same samples, whatever came before and however busy the machine is.
    texts = ["hello", "I stopped.", "What should I do next?", SENTENCES[0]]
    reference = {t: espeak_ng_seconds(t, tmp_path) for t in texts}
    tts = TextToSpeech(None, device=False)
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(2)]  # both cores
    try:
        rendered: dict[str, list[np.ndarray]] = {t: [] for t in texts}
        for i in range(3):
            for text in texts[i % 2:] + texts[:i % 2]:  # a different sentence before each
                path = tmp_path / f"{len(rendered[text])}-{_name(text)}.wav"
                tts.render(text, path)
                rendered[text].append(samples(path))
    finally:
        for process in busy:
            process.kill()
            process.wait()
    for text, takes in rendered.items():
        assert len(takes[0]) / TTS_RATE_HZ == pytest.approx(reference[text], rel=LENGTH_TOLERANCE)
        assert all(np.array_equal(take, takes[0]) for take in takes), (text, [len(t) for t in takes])


def _name(text: str) -> str:
    return re.sub(r"[^a-z]+", "-", text.lower()).strip("-")


# --- any text --------------------------------------------------------------------------------

HOSTILE = {
    "lone surrogate": "say hello \ud800 world",
    "low surrogate": "\udfff go \udc80 forward",
    "escape sequences": "\x1b[31mred\x1b[0m and \x1b]0;title\x07 done",
    "control characters": "go\x00 forward\x07\x08\x0b 1\r\nmeter\x7f\x85",
    "ten thousand characters": "go forward one meter " * 500,
    "only punctuation": "?!...;:,-",
    "emoji and marks": "\U0001f600 \u200b\u202e\ufeff \ufffd",
    "markup": "<speak><audio src='file:///etc/passwd'/></speak> & &amp;",
    "leading dash": "-v xx --help",
}


@pytest.mark.parametrize("text", HOSTILE.values(), ids=HOSTILE.keys())
def test_say_survives_any_text_and_the_next_sentence_is_still_said(tmp_path, text):
    tts = TextToSpeech(tmp_path, device=False)
    hostile = tts.say(text)
    assert hostile.text == text
    assert len(samples(hostile.wav)) > 0
    after = tts.say("What should I do next?")
    assert heard_whole(after.wav, "What should I do next?"), transcribe(after.wav)


def test_a_surrogate_is_said_as_the_words_around_it(tmp_path):
    wav = TextToSpeech(tmp_path, device=False).say("say hello \ud800 world").wav
    assert transcribe(wav).split()[-2:] == ["hello", "world"], transcribe(wav)


def test_a_text_longer_than_the_limit_is_cut_at_a_word(tmp_path):
    from voice.tts import speakable

    text = "forward " * MAX_SPOKEN_CHARS
    spoken = speakable(text)
    assert len(spoken) <= MAX_SPOKEN_CHARS and spoken.endswith("forward") and text.startswith(spoken)


def test_nothing_to_say_is_said_silently(tmp_path):
    tts = TextToSpeech(tmp_path, device=False)
    assert [tts.say(t) for t in ("", "  \n\x1b[0m")] == [Spoken(""), Spoken("  \n\x1b[0m")]
    assert list(tmp_path.iterdir()) == []


def test_what_is_not_text_is_a_speech_error(tmp_path):
    for thing in (None, b"hello", 42):
        with pytest.raises(SpeechError, match="can only say text"):
            TextToSpeech(tmp_path, device=False).say(thing)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(st.characters(codec=None, exclude_categories=()), max_size=200))
def test_any_unicode_string_renders_a_valid_wav_or_a_speech_error(tmp_path, text):
    path = tmp_path / "any.wav"
    try:
        TextToSpeech(None, device=False).render(text, path)
    except SpeechError:
        return
    assert len(samples(path)) > 0


# --- engine faults ---------------------------------------------------------------------------

FAKE = {
    "crash": "import os; os.abort()",
    "hang": "import time; time.sleep(60)",
    "wrong rate": ("import sys, wave\nw = wave.open(sys.argv[1], 'wb'); w.setnchannels(1); "
                   "w.setsampwidth(2); w.setframerate(16000); w.writeframes(bytes(3200)); w.close()"),
    "empty": ("import sys, wave\nw = wave.open(sys.argv[1], 'wb'); w.setnchannels(1); "
              "w.setsampwidth(2); w.setframerate(22050); w.close()"),
    "no file": "pass",
    "error": "import sys; print('engine exploded', file=sys.stderr); sys.exit(3)",
}


def fake_renderer(monkeypatch, faults: list[str]):
    """Each attempt runs the next fake engine in `faults` ('real' for the real renderer)."""
    import voice.tts

    real = voice.tts._command
    attempts = iter(faults)

    def command(backend, text, path):
        fault = next(attempts)
        return real(backend, text, path) if fault == "real" else ([sys.executable, "-c", FAKE[fault], str(path)], None)

    monkeypatch.setattr(voice.tts, "_command", command)
    monkeypatch.setattr(voice.tts, "SYNTH_TIMEOUT_S", 2.0)
    monkeypatch.setattr(voice.tts, "SYNTH_TIMEOUT_S_PER_CHAR", 0.0)


@pytest.mark.parametrize("fault", FAKE)
def test_a_bad_engine_once_is_tried_again(tmp_path, monkeypatch, fault):
    fake_renderer(monkeypatch, [fault, "real"])
    utterance = TextToSpeech(tmp_path, device=False).say(SENTENCES[1])
    assert heard_whole(utterance.wav, SENTENCES[1]), transcribe(utterance.wav)


@pytest.mark.parametrize("fault,message", [
    ("crash", "failed: exit status -6"), ("hang", "did not finish within 2 s"),
    ("wrong rate", "16000 Hz, 1 channel"), ("empty", "WAV is empty"), ("no file", "unreadable"),
    ("error", "engine exploded"),
])
def test_a_bad_engine_twice_is_a_speech_error_and_the_speaker_goes_on(tmp_path, monkeypatch, fault, message):
    fake_renderer(monkeypatch, [fault, fault, "real"])
    tts = TextToSpeech(tmp_path, device=False)
    with pytest.raises(SpeechError, match=f"cannot render 'hello': .*{message}.*; then .*{message}"):
        tts.say("hello")
    assert heard_whole(tts.say(SENTENCES[1]).wav, SENTENCES[1])
    assert [p.name[:4] for p in tmp_path.iterdir()] == ["001-"]


def test_a_fault_outside_the_engine_is_a_speech_error_too(tmp_path, monkeypatch):
    tts = TextToSpeech(tmp_path, device=False)

    def broken(wav, text):
        raise KeyError("a bug of ours")

    monkeypatch.setattr(tts, "_keep", broken)
    with pytest.raises(SpeechError, match="KeyError"):
        tts.say("hello")


# --- a speaker cut off by a signal ----------------------------------------------------------

SAY_IN_A_CHILD = """
import sys
from pathlib import Path
from voice.tts import TextToSpeech
TextToSpeech(Path(sys.argv[1]), device=False).say(sys.argv[2])
"""


def children(pid: int) -> list[int]:
    """The processes whose parent is `pid`."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # it has just exited
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def ended(pid: int, wait_s: float) -> bool:
    deadline = time.monotonic() + wait_s
    while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    return not Path(f"/proc/{pid}").exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_speaker_killed_while_rendering_leaves_no_file_behind(tmp_path, signum):
    """SIGTERM and SIGKILL run no clean-up: every temporary file of a say is in TMPDIR (the
    test's own), which is empty once the process and its renderer have ended."""
    scratch, kept = tmp_path / "tmp", tmp_path / "kept"
    scratch.mkdir()
    text = " ".join(["I would like to order a cup of coffee."] * 50)[:MAX_SPOKEN_CHARS]
    speaker = subprocess.Popen([sys.executable, "-c", SAY_IN_A_CHILD, str(kept), text], cwd=REPO,
                               env=dict(os.environ, TMPDIR=str(scratch)))
    renderer = None
    try:
        deadline = time.monotonic() + 60
        while renderer is None and speaker.poll() is None and time.monotonic() < deadline:
            renderer = next(iter(children(speaker.pid)), None)
            time.sleep(0.01)
        assert renderer is not None, "the renderer never started"
        speaker.send_signal(signum)
        speaker.wait(timeout=30)
        assert ended(renderer, 120), "the renderer did not end"
    finally:
        if speaker.poll() is None:
            speaker.kill()
            speaker.wait()
        if renderer is not None and not ended(renderer, 0) and \
                b"voice.synthesiser" in Path(f"/proc/{renderer}/cmdline").read_bytes():
            os.kill(renderer, signal.SIGKILL)  # the renderer our speaker started
    assert speaker.returncode == -signum  # cut off mid-say, not finished
    assert list(scratch.iterdir()) == []
    assert list(kept.iterdir()) == []


# --- --say-to numbering ----------------------------------------------------------------------

def test_numbering_goes_on_after_the_files_already_in_the_folder(tmp_path):
    (tmp_path / "001-hello.wav").write_bytes(b"earlier")
    (tmp_path / "041-go-forward.wav").write_bytes(b"earlier too")
    (tmp_path / "notes.txt").write_text("not a WAV")
    wav = TextToSpeech(tmp_path, device=False).say("hello").wav
    assert wav.name == "042-hello.wav"
    assert (tmp_path / "001-hello.wav").read_bytes() == b"earlier"
    assert (tmp_path / "041-go-forward.wav").read_bytes() == b"earlier too"


def test_two_speakers_on_one_folder_never_overwrite_each_other(tmp_path):
    # Two daemons (or a daemon restarted while the old one still speaks) share --say-to DIR.
    first, second = TextToSpeech(tmp_path, device=False), TextToSpeech(tmp_path, device=False)
    spoken = [first.say("hello"), second.say("hello"), first.say("hi"), second.say("hello")]
    names = [u.wav.name for u in spoken]
    assert names == ["001-hello.wav", "002-hello.wav", "003-hi.wav", "004-hello.wav"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # no partial files are left


def test_a_folder_that_cannot_be_written_is_a_speech_error(tmp_path):
    # (root writes through any mode bits, so the folder is replaced by a file instead)
    tts = TextToSpeech(tmp_path / "said", device=False)
    (tmp_path / "said").rmdir()
    (tmp_path / "said").write_text("a file where the folder was")
    with pytest.raises(SpeechError, match="cannot keep the spoken WAV in"):
        tts.say("hello")
