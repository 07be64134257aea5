"""Regenerate the recorded-instruction fixtures and their manifest (audio_fixtures/).

    .venv/bin/python audio_fixtures/generate.py [--only dialogue]

The base family: every utterance of the paper's conversations (Figures 4, 5, 7), its §4
paraphrases, every keyword and number form of the command language, the negatives, plus silence
and noise, spoken by espeak-ng with several voices and rates, resampled to 16 kHz mono 16-bit and
padded with silence (0.4 s before, 0.6 s after, as a push-to-talk recording has). Noisy copies at
20, 10 and 5 dB SNR add white Gaussian noise from a fixed seed per file (SNR = speech power over
the voiced part / noise power). Files are FLAC (soundfile reads it; half the size of WAV).

The other families sound like people in rooms (docs/testing.md has the table):
- pauses: commands said in two parts with a pause at a phrase boundary (the parts spoken
  separately and spliced with 0.4, 0.7 or 1.0 s of silence, or one rendering with a comma and an
  SSML break); the manifest's `pause_s` is where the pause is in the file;
- far, reverb, tempo, noise: the everyday commands (EVERYDAY, their first base rendering) at -30
  and -40 dBFS peak over a quiet room tone and near clipping; through sox `reverb` in two rooms;
  through sox `tempo` at 0.85x and 1.15x; over pink, brown, fan and babble noise at 10 and 5 dB;
- unseen voices: the everyday commands in espeak-ng voices the base family does not use, clean
  and over pink noise;
- fragments and answers: the tail of a step said on its own ("max five meters") and the answers to
  a did-you-mean question ("the first one", "sixty", "yes");
- dialogue: several steps in one utterance ("forward two meters then turn left"), a turn by its
  sense ("turn ninety degrees clockwise"), and the questions, dry runs and edits of a taught task
  ("what does get coffee do", "try get coffee", "in get coffee delete step two"); `--only
  dialogue` makes this family alone, every other file and manifest entry kept as it is.
Noise is numpy's, from a seed made of the file name; sox runs without dither, so the same
espeak-ng and sox give the same files, byte for byte.

`manifest.json` lists for each file its family and condition, its spoken text, its transcript (the
words a recogniser should write: lower case, no punctuation) and the expected command:
`nlu.parser.parse(transcript).to_dict()` computed here, at generation time (regenerate when the
parser changes).
"""

from __future__ import annotations

import functools
import json
import re
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

import numpy as np
import soundfile

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from nlu.parser import parse  # noqa: E402
from voice.chunks import SAMPLE_RATE_HZ, Resampler, float_to_int16  # noqa: E402

VOICES = ("en-us", "en", "en+m3", "en+f3")
RATES_WPM = (140, 160, 180)
SNRS_DB = (20, 10, 5)
LEAD_S, TAIL_S = 0.4, 0.6
PEAK = 0.5  # espeak's output normalised to -6 dBFS peak, a plausible microphone level

# (set, id, spoken text). Ids are stable file-name stems.
UTTERANCES: list[tuple[str, str, str]] = [
    # Figure 4: "follow the sign"
    ("fig4", "fig4_01", "While landmark 1 is visible"),
    ("fig4", "fig4_02", "Turn until landmark 1 is ahead"),
    ("fig4", "fig4_03", "Forward until 0.5 meters from Landmark 1 max 0.2 meters"),
    ("fig4", "fig4_04", "End Loop"),
    ("fig4", "fig4_05", "Stop"),
    # Figure 5: "get coffee"
    ("fig5", "fig5_01", "Move Forward until you are 0.1 meters from Landmark 1 max 5 meters"),
    ("fig5", "fig5_02", "Turn right until you are 30 degrees from Landmark 2"),
    ("fig5", "fig5_03", "Forward 5 meters"),
    ("fig5", "fig5_04", "Turn left"),
    ("fig5", "fig5_05", "If Landmark 3 is visible"),
    ("fig5", "fig5_06", "Say I would like to order a cup of coffee"),
    ("fig5", "fig5_07", "End If"),
    ("fig5", "fig5_08", "Shutdown"),
    ("fig5", "fig5_09", "Stop"),
    # Figure 7: correction
    ("fig7", "fig7_01", "Revert"),
    ("fig7", "fig7_02", "Forward 6 meters"),
    ("fig7", "fig7_03", "Confirm"),
    # §4 paraphrases
    ("paraphrase", "para_01", "turn right for 60 degrees"),
    ("paraphrase", "para_02", "turn to your right 60 degrees"),
    ("paraphrase", "para_03", "go forward 5 meters"),
    # keywords
    ("keywords", "kw_backward", "go backward 2 meters"),
    ("keywords", "kw_backwards_cm", "move backwards 50 centimeters"),
    ("keywords", "kw_turn_around", "turn around"),
    ("keywords", "kw_rotate", "rotate left 90 degrees"),
    ("keywords", "kw_drive", "drive forward 3 meters"),
    ("keywords", "kw_talk", "talk hello"),
    ("keywords", "kw_say_free", "say the kitchen is closed today"),
    ("keywords", "kw_until_visible", "turn left until landmark 2 is visible"),
    ("keywords", "kw_until_not_visible", "turn right until landmark 3 is not visible"),
    ("keywords", "kw_until_see", "go forward until you see landmark 4"),
    ("keywords", "kw_facing", "turn until you are facing landmark 1"),
    ("keywords", "kw_distance_cm", "forward until you are 30 centimeters from landmark 2 max 3 meters"),
    ("keywords", "kw_if_not", "if landmark 4 is not visible"),
    ("keywords", "kw_if_seen", "if landmark 2 is seen"),
    ("keywords", "kw_else", "else"),
    ("keywords", "kw_otherwise", "otherwise"),
    ("keywords", "kw_while_not", "while landmark 2 is not visible"),
    ("keywords", "kw_end_while", "end while"),
    ("keywords", "kw_do", "do the following"),
    ("keywords", "kw_do_while", "do while landmark 1 is visible"),
    ("keywords", "kw_repeat_while", "repeat while landmark 3 is not visible"),
    ("keywords", "kw_end", "end"),
    ("keywords", "kw_nothing", "nothing"),
    ("keywords", "kw_save", "save as get coffee"),
    ("keywords", "kw_save_follow", "save the task as follow the sign"),
    ("keywords", "kw_load", "load get coffee"),
    ("keywords", "kw_run", "run get coffee"),
    ("keywords", "kw_shut_down", "shut down"),
    ("keywords", "kw_cancel", "cancel"),
    ("keywords", "kw_undo", "undo"),
    ("keywords", "kw_confirmed", "confirmed"),
    ("keywords", "kw_please", "please go forward 2 meters"),
    # number forms
    ("numbers", "num_zero_point_one", "go forward zero point one meters"),
    ("numbers", "num_one_point_five", "go forward one point five meters"),
    ("numbers", "num_forty_five", "turn left forty five degrees"),
    ("numbers", "num_120_words", "turn right one hundred and twenty degrees"),
    ("numbers", "num_180", "turn right 180 degrees"),
    ("numbers", "num_half", "go forward half a meter"),
    ("numbers", "num_and_a_half", "go forward one and a half meters"),
    ("numbers", "num_seven", "forward 7 meters"),
    ("numbers", "num_eight", "backward 8 meters"),
    ("numbers", "num_nine", "forward 9 meters"),
    ("numbers", "num_ten", "forward 10 meters"),
    ("numbers", "num_twelve", "turn left 12 degrees"),
    ("numbers", "num_fifteen", "turn right 15 degrees"),
    ("numbers", "num_twenty", "go forward 20 centimeters"),
    ("numbers", "num_seventy_five", "turn left 75 degrees"),
    ("numbers", "num_radian", "turn left 1 radian"),
    ("numbers", "num_landmark_9", "turn until landmark 9 is ahead"),
    ("numbers", "num_landmark_6", "if landmark 6 is visible"),
    ("numbers", "num_four", "forward 4 meters"),
    # negatives: not commands (the paper's documented limit, and out-of-vocabulary speech)
    ("negative", "neg_more_away", "it is 5 more meters away"),
    ("negative", "neg_time", "what time is it"),
    ("negative", "neg_weather", "how is the weather today"),
    ("negative", "neg_hello", "hello there"),
    ("keywords", "kw_correct", "correct get coffee"),  # appended: earlier files keep their voices
]

# Two clean renderings of every utterance; the first one also gets the noisy copies.
CLEAN_VARIANTS = 2


def transcript_of(text: str) -> str:
    """The words a recogniser should write for `text`: lower case (the pronoun I excepted), no
    punctuation outside numbers."""
    words = re.sub(r"[^\w.' ]", " ", text).split()
    words = [w.strip(".") if not re.fullmatch(r"\d+(\.\d+)?", w) else w for w in words]
    return " ".join("I" if w.lower() == "i" else w.lower() for w in words if w)


def expected_command(transcript: str) -> dict:
    return parse(transcript).to_dict()


def voice_for(index: int, variant: int) -> tuple[str, int]:
    """Deterministic voice/rate rotation so every voice and rate is used across the set."""
    voice = VOICES[(index + 2 * variant) % len(VOICES)]
    rate = RATES_WPM[(index + variant) % len(RATES_WPM)]
    return voice, rate


def espeak(text: str, voice: str, rate: int, ssml: bool = False) -> np.ndarray:
    """espeak-ng's rendering of `text` as float samples at 16 kHz (its own level, no padding)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "s.wav"
        subprocess.run(["espeak-ng", *(["-m"] if ssml else []), "-v", voice, "-s", str(rate),
                        "-w", str(out), text], check=True, capture_output=True)
        data, rate_hz = soundfile.read(out, dtype="float32", always_2d=True)
    mono = data.mean(axis=1)
    resampler = Resampler(rate_hz)
    return np.concatenate([resampler.process(mono), resampler.flush()])


def normalised(speech: np.ndarray, peak: float = PEAK) -> np.ndarray:
    return speech / max(1e-6, float(np.max(np.abs(speech)))) * peak


def padded(speech: np.ndarray) -> np.ndarray:
    lead = np.zeros(int(LEAD_S * SAMPLE_RATE_HZ), np.float32)
    tail = np.zeros(int(TAIL_S * SAMPLE_RATE_HZ), np.float32)
    return np.concatenate([lead, speech, tail]).astype(np.float32)


def speak(text: str, voice: str, rate: int) -> np.ndarray:
    """espeak-ng -> float samples at 16 kHz, normalised to PEAK, padded with silence."""
    return padded(normalised(espeak(text, voice, rate)))


def speech_power(x: np.ndarray) -> float:
    """Mean power over the voiced 30 ms frames (those within 30 dB of the loudest)."""
    frames = x[: len(x) // 480 * 480].reshape(-1, 480)
    power = (frames.astype(np.float64) ** 2).mean(axis=1)
    voiced = power[power > power.max() * 1e-3]
    return float(voiced.mean())


def add_noise(x: np.ndarray, snr_db: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sigma = np.sqrt(speech_power(x) / 10 ** (snr_db / 10))
    noisy = x + rng.normal(0.0, sigma, len(x)).astype(np.float32)
    return np.clip(noisy, -1.0, 1.0)


def seed_of(name: str) -> int:
    return zlib.crc32(name.encode())


def write(path: Path, x: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    soundfile.write(path, float_to_int16(x), SAMPLE_RATE_HZ, format="FLAC", subtype="PCM_16")


def entry(file: Path, set_: str, uid: str, text: str, voice: str | None, rate: int | None,
          snr_db: float | None, family: str = "base", condition: str = "clean", **extra) -> dict:
    transcript = transcript_of(text)
    return {"file": file.relative_to(ROOT).as_posix(), "id": uid, "set": set_, "family": family,
            "condition": condition, "text": text, "transcript": transcript, "voice": voice,
            "rate_wpm": rate, "snr_db": snr_db, **extra, "expected": expected_command(transcript)}


def stem_of(uid: str, voice: str, rate: int) -> str:
    return f"{uid}__{voice.replace('+', '-')}_{rate}"


def base_fixtures() -> list[dict]:
    """The base family: two clean renderings of every utterance, white-noise copies of the first,
    and the non-speech files."""
    manifest: list[dict] = []
    for index, (set_, uid, text) in enumerate(UTTERANCES):
        for variant in range(CLEAN_VARIANTS):
            voice, rate = voice_for(index, variant)
            x = speak(text, voice, rate)
            stem = stem_of(uid, voice, rate)
            path = ROOT / "clean" / f"{stem}.flac"
            write(path, x)
            manifest.append(entry(path, set_, uid, text, voice, rate, None))
            if variant == 0:
                for snr in SNRS_DB:
                    noisy_path = ROOT / "noisy" / f"{stem}__snr{snr}.flac"
                    write(noisy_path, add_noise(x, snr, seed_of(noisy_path.name)))
                    manifest.append(entry(noisy_path, set_, uid, text, voice, rate, snr,
                                          condition=f"white {snr} dB"))
    # Non-speech: nothing may come out of these but "not understood".
    rng = np.random.default_rng(seed_of("nonspeech"))
    n = 3 * SAMPLE_RATE_HZ
    t = np.arange(n) / SAMPLE_RATE_HZ
    nonspeech = {
        "silence_digital": np.zeros(n, np.float32),
        "silence_room_tone": rng.normal(0, 10 ** (-60 / 20), n).astype(np.float32),
        "noise_white": rng.normal(0, 10 ** (-20 / 20), n).astype(np.float32),
        "noise_hum_50hz": (0.1 * np.sin(2 * np.pi * 50 * t)).astype(np.float32),
        "noise_click": np.where((t > 1.0) & (t < 1.02), 0.6, 0.0).astype(np.float32)
        * rng.normal(0, 1, n).astype(np.float32),
    }
    for name, x in nonspeech.items():
        path = ROOT / "nonspeech" / f"{name}.flac"
        write(path, x)
        manifest.append(entry(path, "nonspeech", name, "", None, None, None))
    return manifest


# ---------------------------------------------------------------------------------------------
# Pauses: a command said in two parts with a pause at a natural phrase boundary. The
# transcript is the whole command; `pause_s` is where the pause is in the file.

# (id, first part, second part): every kind of boundary where a speaker stops to think.
PAUSED: list[tuple[str, str, str]] = [
    ("pause_max_distance", "Move forward until you are 0.1 meters from landmark 1", "max 5 meters"),
    ("pause_max_short", "Forward until 0.5 meters from landmark 1", "max 2 meters"),
    ("pause_turn_degrees", "Turn to your right", "60 degrees"),
    ("pause_max_angle", "turn right until you are 30 degrees from landmark 2", "max 90 degrees"),
    ("pause_forward_distance", "go forward", "3 meters"),
    ("pause_say", "say", "I would like to order a cup of coffee"),
    ("pause_if_landmark", "if landmark", "3 is visible"),
    ("pause_from_landmark", "forward until you are 30 centimeters", "from landmark 2 max 3 meters"),
    ("pause_until", "go forward until", "you see landmark 4"),
    ("pause_turn_until", "turn left until", "landmark 2 is visible"),
    ("pause_turn_left_degrees", "turn left", "45 degrees"),
    ("pause_save_as", "save the task as", "get coffee"),
]
SPLICED_PAUSES_S = (0.4, 0.7, 1.0)
COMMA_BREAK_MS = 500  # the comma's pause, lengthened to an ordinary thinking pause (our choice)
SILENT = 10 ** (-50 / 20)  # below this (relative to the peak) a sample counts as silence


def seconds(sample: int) -> float:
    """A sample index as a time in the file (exact to well below a sample)."""
    return round(sample / SAMPLE_RATE_HZ, 6)


def voiced_span(x: np.ndarray, threshold: float) -> tuple[int, int]:
    """First and one-past-last sample above `threshold`."""
    loud = np.flatnonzero(np.abs(x) > threshold)
    return int(loud[0]), int(loud[-1]) + 1


def spliced(first: str, second: str, voice: str, rate: int,
            pause_s: float) -> tuple[np.ndarray, list[float]]:
    """The two parts spoken separately (same voice and rate), the silence between them trimmed
    and replaced by exactly `pause_s` of silence; both parts scaled by one gain."""
    a, b = espeak(first, voice, rate), espeak(second, voice, rate)
    threshold = SILENT * max(float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    a = a[: voiced_span(a, threshold)[1]]
    b = b[voiced_span(b, threshold)[0]:]
    gap = np.zeros(int(round(pause_s * SAMPLE_RATE_HZ)), np.float32)
    x = padded(normalised(np.concatenate([a, gap, b]).astype(np.float32)))
    start = int(LEAD_S * SAMPLE_RATE_HZ) + len(a)
    return x, [seconds(start), seconds(start + len(gap))]


def longest_gap(x: np.ndarray, threshold: float, frame: int = 80) -> tuple[int, int]:
    """The longest run of 5 ms frames whose samples all stay below `threshold`, between the
    first and the last voiced sample (sample indices)."""
    lo, hi = voiced_span(x, threshold)
    inner = x[lo: lo + (hi - lo) // frame * frame].reshape(-1, frame)
    quiet = np.concatenate([[False], np.max(np.abs(inner), axis=1) <= threshold, [False]])
    edges = np.flatnonzero(np.diff(quiet.astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2]
    longest = int(np.argmax(ends - starts))
    return lo + int(starts[longest]) * frame, lo + int(ends[longest]) * frame


def comma_paused(first: str, second: str, voice: str,
                 rate: int) -> tuple[np.ndarray, list[float], str]:
    """The command spoken in one go with a comma and an SSML break at the boundary; the pause is
    measured in the rendering (the longest silence inside the speech)."""
    text = f"{first}, {second}"
    ssml = f'{first}, <break time="{COMMA_BREAK_MS}ms"/> {second}'
    x = padded(normalised(espeak(ssml, voice, rate, ssml=True)))
    start, end = longest_gap(x, SILENT * PEAK)
    return x, [seconds(start), seconds(end)], text


def pause_fixtures() -> list[dict]:
    manifest: list[dict] = []
    for index, (uid, first, second) in enumerate(PAUSED):
        voice, rate = voice_for(index, 0)
        stem = stem_of(uid, voice, rate)
        for pause_s in SPLICED_PAUSES_S:
            x, place = spliced(first, second, voice, rate, pause_s)
            path = ROOT / "pauses" / f"{stem}__sox{int(pause_s * 1000)}ms.flac"
            write(path, x)
            manifest.append(entry(path, "pauses", uid, f"{first} {second}", voice, rate, None,
                                  "pauses", f"sox {pause_s:.1f} s", pause_s=place))
        x, place, text = comma_paused(first, second, voice, rate)
        path = ROOT / "pauses" / f"{stem}__comma.flac"
        write(path, x)
        manifest.append(entry(path, "pauses", uid, text, voice, rate, None, "pauses",
                              "espeak comma", pause_s=place))
    return manifest


# ---------------------------------------------------------------------------------------------
# Fragments and answers: the short utterances of a continued command and of a did-you-mean answer.

FRAGMENTS: list[tuple[str, str]] = [
    ("frag_max_five", "max five meters"),
    ("frag_sixty_degrees", "sixty degrees"),
    ("frag_from_landmark_two", "from landmark two"),
    ("frag_at_most_two", "at most two meters"),
]
ANSWERS: list[tuple[str, str]] = [
    ("ans_first", "the first one"),
    ("ans_second", "the second one"),
    ("ans_sixty", "sixty"),
    ("ans_sixteen", "sixteen"),
    ("ans_yes", "yes"),
    ("ans_no", "no"),
]


# Dialogue: several steps in one utterance, a turn by its sense, and the questions and edits of a
# taught task (docs/task-format.md).
DIALOGUE: list[tuple[str, str]] = [
    ("dlg_seq_then", "forward two meters then turn left"),
    ("dlg_seq_and", "go forward two meters and turn right thirty degrees"),
    ("dlg_seq_say_stop", "say hello and then stop"),
    ("dlg_clockwise", "turn ninety degrees clockwise"),
    ("dlg_describe", "what does get coffee do"),
    ("dlg_edit_add", "in get coffee after step three add turn left"),
    ("dlg_edit_delete", "in get coffee delete step two"),
    ("dlg_try", "try get coffee"),
]


def short_fixtures() -> list[dict]:
    manifest: list[dict] = []
    for family, items in (("fragments", FRAGMENTS), ("answers", ANSWERS)):
        for index, (uid, text) in enumerate(items):
            voice, rate = voice_for(index, 0)
            path = ROOT / family / f"{stem_of(uid, voice, rate)}.flac"
            write(path, speak(text, voice, rate))
            manifest.append(entry(path, family, uid, text, voice, rate, None, family, "clean"))
    return manifest


# ---------------------------------------------------------------------------------------------
# Everyday commands in rooms: one rendering of each utterance of EVERYDAY (the first clean
# rendering of the base family: same voice, rate and samples) heard far away, in reverberation,
# said slower and faster, over coloured noise and babble; and the same commands in voices the
# base family does not use.

EVERYDAY = (
    "fig4_01", "fig4_02", "fig4_03", "fig4_04", "fig4_05",
    "fig5_01", "fig5_02", "fig5_03", "fig5_04", "fig5_05", "fig5_06", "fig5_07", "fig5_08",
    "fig7_01", "fig7_02", "fig7_03",
    "para_01", "para_02", "para_03",
    "kw_backward", "kw_rotate", "kw_until_visible", "kw_facing", "kw_distance_cm",
    "kw_save", "kw_run", "kw_cancel", "kw_undo",
    "num_forty_five", "num_120_words",
    "neg_more_away", "neg_time", "neg_weather",
)
ROOM_TONE_DBFS = -75.0  # RMS of the quiet room under the far talker
FAR_PEAKS_DBFS = (-30.0, -40.0)
CLIP_DBFS = -0.3  # the near-clipping condition: the converter's ceiling
CLIPPED_FRACTION = 5e-4  # of the samples, flattened at the ceiling
# sox reverb: reverberance %, HF damping %, room scale %, stereo depth %, pre-delay ms, wet gain dB
# (our choice of two rooms: an office and a hall).
ROOMS = {"small room": ("40", "60", "30", "0", "5", "0"),
         "large room": ("80", "40", "100", "0", "30", "0")}
TEMPOS = (0.85, 1.15)
NOISE_SNRS_DB = (10, 5)
NOISES = ("pink", "brown", "fan", "babble")
UNSEEN_VOICES = ("en-gb-scotland", "en-029", "en-gb-x-rp", "en-us+m5", "en+f5", "en-gb-x-gbcwmd",
                 "en-us-nyc")
# Babble: these voices each read BABBLE_TEXT (no command words), mixed at equal level with a
# random offset each (so the talkers never line up).
BABBLE_VOICES = ("en-gb-x-gbclan", "en+f2", "en-us+f3", "en+m7", "en-gb+m2")
BABBLE_TALKERS = 4
BABBLE_TEXT = (
    "I think the meeting was moved to Thursday, but nobody told the people upstairs. "
    "Did you already have lunch? The new place near the station is quite good, and cheap. "
    "My sister called yesterday about the holidays; we still have not decided anything. "
    "Honestly the printer on the third floor has been broken for a week. "
    "Could you send me the slides after the talk? I would like to read them again. "
    "The weather was lovely this morning, although it will probably rain tonight."
)


def everyday() -> list[tuple[str, str, str, str, int]]:
    """(set, id, text, voice, rate) of every EVERYDAY utterance, in the voice and rate of its first
    base rendering."""
    index = {uid: i for i, (_, uid, _) in enumerate(UTTERANCES)}
    out = []
    for uid in EVERYDAY:
        set_, _, text = UTTERANCES[index[uid]]
        voice, rate = voice_for(index[uid], 0)
        out.append((set_, uid, text, voice, rate))
    return out


def coloured_noise(n: int, exponent: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-RMS noise whose power falls as 1/f**exponent (1 pink, 2 brown) above 20 Hz, nothing
    below (a microphone's high-pass)."""
    spectrum = np.fft.rfft(rng.normal(0.0, 1.0, n))
    f = np.fft.rfftfreq(n, 1 / SAMPLE_RATE_HZ)
    spectrum *= np.where(f >= 20.0, np.maximum(f, 20.0) ** (-exponent / 2), 0.0)
    x = np.fft.irfft(spectrum, n)
    return (x / np.sqrt(np.mean(x ** 2))).astype(np.float32)


def fan_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """A fan: blade-pass hum at about 120 Hz with decaying harmonics and a slow wobble, plus
    low-passed broadband air noise, at equal power; unit RMS."""
    t = np.arange(n) / SAMPLE_RATE_HZ
    f0 = 120.0 * (1 + 0.01 * rng.uniform(-1, 1))
    wobble = 1 + 0.1 * np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 2 * np.pi))
    hum = sum(np.sin(2 * np.pi * k * f0 * t + rng.uniform(0, 2 * np.pi)) / k for k in range(1, 7))
    hum = hum * wobble
    spectrum = np.fft.rfft(rng.normal(0.0, 1.0, n))
    f = np.fft.rfftfreq(n, 1 / SAMPLE_RATE_HZ)
    spectrum *= np.where(f >= 20.0, 1 / (1 + (f / 800.0) ** 2), 0.0)
    air = np.fft.irfft(spectrum, n)
    x = hum / np.sqrt(np.mean(hum ** 2)) + air / np.sqrt(np.mean(air ** 2))
    return (x / np.sqrt(np.mean(x ** 2))).astype(np.float32)


@functools.lru_cache(maxsize=None)
def babble_track(voice: str) -> np.ndarray:
    return normalised(espeak(BABBLE_TEXT, voice, 160))


def babble_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """BABBLE_TALKERS of BABBLE_VOICES (chosen by `rng`) talking at once, each from a random
    point of its reading, at equal RMS; unit RMS."""
    talkers = rng.choice(len(BABBLE_VOICES), BABBLE_TALKERS, replace=False)
    x = np.zeros(n, np.float64)
    for talker in talkers:
        track = babble_track(BABBLE_VOICES[int(talker)])
        start = int(rng.integers(0, len(track)))
        part = np.resize(np.roll(track, -start), n).astype(np.float64)
        x += part / np.sqrt(np.mean(part ** 2))
    return (x / np.sqrt(np.mean(x ** 2))).astype(np.float32)


def noise_of(kind: str, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "pink":
        return coloured_noise(n, 1.0, rng)
    if kind == "brown":
        return coloured_noise(n, 2.0, rng)
    if kind == "fan":
        return fan_noise(n, rng)
    if kind == "babble":
        return babble_noise(n, rng)
    raise ValueError(f"unknown noise {kind!r}")


def mixed(x: np.ndarray, noise: np.ndarray, snr_db: float) -> np.ndarray:
    """`x` plus `noise` scaled to `snr_db` (speech power over the voiced part / noise power)."""
    gain = np.sqrt(speech_power(x) / 10 ** (snr_db / 10) / np.mean(noise.astype(np.float64) ** 2))
    return np.clip(x + gain * noise, -1.0, 1.0).astype(np.float32)


def far(x: np.ndarray, peak_dbfs: float, seed: int) -> np.ndarray:
    """`x` at `peak_dbfs` peak over the room tone."""
    tone = coloured_noise(len(x), 1.0, np.random.default_rng(seed)) * 10 ** (ROOM_TONE_DBFS / 20)
    return (normalised(x, 10 ** (peak_dbfs / 20)) + tone).astype(np.float32)


def near_clipping(x: np.ndarray, seed: int) -> np.ndarray:
    """`x` so loud that CLIPPED_FRACTION of its samples flatten at CLIP_DBFS, over the room tone."""
    ceiling = 10 ** (CLIP_DBFS / 20)
    level = float(np.quantile(np.abs(x), 1 - CLIPPED_FRACTION))
    tone = coloured_noise(len(x), 1.0, np.random.default_rng(seed)) * 10 ** (ROOM_TONE_DBFS / 20)
    return np.clip(x * (ceiling / level) + tone, -ceiling, ceiling).astype(np.float32)


def sox(x: np.ndarray, *effect: str) -> np.ndarray:
    """`x` through one sox effect, as 32-bit float (no dither: -D; repeatable: -R)."""
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.wav", Path(tmp) / "out.wav"
        soundfile.write(src, x, SAMPLE_RATE_HZ, subtype="FLOAT")
        subprocess.run(["sox", "-D", "-R", "-V1", str(src), "-e", "floating-point", "-b", "32",
                        str(dst), *effect], check=True, capture_output=True)
        y, rate_hz = soundfile.read(dst, dtype="float32", always_2d=True)
    assert rate_hz == SAMPLE_RATE_HZ, rate_hz
    return y.mean(axis=1)


def slug(condition: str) -> str:
    """A condition as a file-name part: "-30 dBFS" -> "m30_dbfs", "0.85x" -> "085x"."""
    name = condition.lower().replace("-", "m").replace(".", "")
    return re.sub(r"[^a-z0-9]+", "_", name).strip("_")


def room_fixtures() -> list[dict]:
    manifest: list[dict] = []

    def add(family: str, condition: str, set_: str, uid: str, text: str, voice: str, rate: int,
            snr_db: float | None, make) -> None:
        stem = f"{stem_of(uid, voice, rate)}__{slug(condition)}"
        path = ROOT / FAMILY_FOLDERS[family] / f"{stem}.flac"
        write(path, make(seed_of(path.name)))
        manifest.append(entry(path, set_, uid, text, voice, rate, snr_db, family, condition))

    for set_, uid, text, voice, rate in everyday():
        speech = normalised(espeak(text, voice, rate))
        x = padded(speech)  # the same samples as the base family's first clean rendering
        for peak in FAR_PEAKS_DBFS:
            add("far", f"{peak:.0f} dBFS", set_, uid, text, voice, rate, None,
                lambda seed, peak=peak: far(x, peak, seed))
        add("far", "near clipping", set_, uid, text, voice, rate, None,
            lambda seed: near_clipping(x, seed))
        for room, params in ROOMS.items():
            add("reverb", room, set_, uid, text, voice, rate, None,
                lambda seed, params=params: normalised(sox(x, "reverb", *params)))
        for tempo in TEMPOS:
            add("tempo", f"{tempo:.2f}x", set_, uid, text, voice, rate, None,
                lambda seed, tempo=tempo: padded(normalised(sox(speech, "tempo", "-s",
                                                                 str(tempo)))))
        for kind in NOISES:
            for snr in NOISE_SNRS_DB:
                add("noise", f"{kind} {snr} dB", set_, uid, text, voice, rate, snr,
                    lambda seed, kind=kind, snr=snr: mixed(x, noise_of(kind, len(x), seed), snr))
    for index, (set_, uid, text, _, _) in enumerate(everyday()):
        voice, rate = UNSEEN_VOICES[index % len(UNSEEN_VOICES)], RATES_WPM[index % len(RATES_WPM)]
        x = speak(text, voice, rate)
        add("unseen voices", "clean", set_, uid, text, voice, rate, None, lambda seed: x)
        add("unseen voices", "pink 10 dB", set_, uid, text, voice, rate, 10,
            lambda seed: mixed(x, noise_of("pink", len(x), seed), 10))
    return manifest


FAMILY_FOLDERS = {"far": "far", "reverb": "reverb", "tempo": "tempo", "noise": "noise",
                  "unseen voices": "unseen_voices"}
def dialogue_fixtures() -> list[dict]:
    manifest: list[dict] = []
    for index, (uid, text) in enumerate(DIALOGUE):
        voice, rate = voice_for(index, 0)
        path = ROOT / "dialogue" / f"{stem_of(uid, voice, rate)}.flac"
        write(path, speak(text, voice, rate))
        manifest.append(entry(path, "dialogue", uid, text, voice, rate, None, "dialogue", "clean"))
    return manifest


FOLDERS = ("clean", "noisy", "nonspeech", "pauses", "fragments", "answers", "dialogue",
           *FAMILY_FOLDERS.values())
# the families that can be made on their own (`--only`), each by its function
ALONE = {"dialogue": dialogue_fixtures}


def generate(only: str | None = None) -> list[dict]:
    """Every family (the files rewritten, byte for byte the same when nothing changed), or with
    `only` one of ALONE: its files and manifest entries, every other entry kept as it was."""
    if only is not None:
        old = json.loads((ROOT / "manifest.json").read_text())["files"]
        manifest = [e for e in old if e["family"] != only] + ALONE[only]()
    else:
        manifest = (base_fixtures() + pause_fixtures() + short_fixtures() + room_fixtures() +
                    dialogue_fixtures())
    # Files of ours that are no longer generated go; every other file was just rewritten.
    listed = {ROOT / e["file"] for e in manifest}
    for folder in FOLDERS:
        for path in (ROOT / folder).glob("*.flac"):
            if path not in listed:
                path.unlink()
    (ROOT / "manifest.json").write_text(json.dumps(
        {"format": "teachbot-audio-fixtures", "version": 2, "sample_rate_hz": SAMPLE_RATE_HZ,
         "generator": "audio_fixtures/generate.py", "espeak_ng": _espeak_version(),
         "families": sorted({e["family"] for e in manifest}), "files": manifest}, indent=1) + "\n")
    return manifest


def _espeak_version() -> str:
    run = subprocess.run(["espeak-ng", "--version"], capture_output=True, text=True)
    return run.stdout.strip()


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(ALONE), default=None,
                        help="make only this family; every other file and entry stays as it is")
    files = generate(parser.parse_args().only)
    size = sum((ROOT / f["file"]).stat().st_size for f in files)
    print(f"{len(files)} files, {size / 1e6:.1f} MB, manifest {ROOT / 'manifest.json'}")
    not_understood = [f["id"] for f in files if not f["expected"]["understood"] and f["set"] not in
                      ("negative", "nonspeech", "fragments", "answers")]
    if not_understood:
        print("warning: expected commands not understood by the parser:",
              sorted(set(not_understood)))
