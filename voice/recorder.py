"""The microphone: a sounddevice (PortAudio) `InputStream` at the device's own rate, resampled to
the 16 kHz mono chunks of `voice/chunks.py` (§4: "an audio record process is launched when the
Speak button is pressed").

`Microphone` is a context manager: `open()` starts the stream, `chunks()` yields chunks while it
runs, `close()` stops it. The PortAudio callback only copies blocks into a queue; resampling and
chunking happen in the reader, with the same `ChunkStream` file replay uses. `calibrate()`
measures the noise floor for `teachbot listen --calibrate`.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from voice.chunks import CHUNK_S, ChunkStream, chunk_energy_dbfs
from voice.devices import devices as list_devices, portaudio
from api.errors import AudioError

BLOCK_S = 0.02  # PortAudio block length: 20 ms
STALL_TIMEOUT_S = 3.0  # no audio at all for this long: the device is gone



def input_devices() -> list[dict]:
    """The input devices PortAudio sees: index, name, channels, default rate."""
    return list_devices("input")


def resolve_device(device: str | int | None):
    """A device given by index, by (part of) its name, or None for the default input."""
    if device is None or isinstance(device, int):
        return device
    text = str(device)
    if text.isdigit():
        return int(text)
    match = _matching(text)
    if not match:
        # PortAudio lists devices once, when it starts; a sound server that came up later (a
        # PulseAudio started after us) is seen only after PortAudio is restarted.
        _refresh_portaudio()
        match = _matching(text)
    if not match:
        devices = input_devices()
        names = ", ".join(f"{d['index']}: {d['name']}" for d in devices) or "none"
        raise AudioError(f"no input device matches {text!r}; input devices: {names}")
    return match[0]["index"]


def _matching(text: str) -> list[dict]:
    devices = input_devices()
    exact = [d for d in devices if d["name"] == text]
    return exact or [d for d in devices if text.lower() in d["name"].lower()]


def _refresh_portaudio() -> None:
    """Re-read PortAudio's device list (sounddevice has no public call for it)."""
    sd = portaudio()
    try:
        sd._terminate()
        sd._initialize()
    except (AttributeError, sd.PortAudioError):
        pass


class Microphone:
    """A live 16 kHz chunk source from a PortAudio input device."""

    def __init__(self, device: str | int | None = None, rate_hz: int | None = None) -> None:
        self.device = device
        self.rate_hz = rate_hz
        self.stream = None
        self.blocks: queue.Queue = queue.Queue()
        self.overflows = 0
        self.lock = threading.Lock()

    def open(self) -> "Microphone":
        sd = portaudio()
        try:
            index = resolve_device(self.device)
            info = sd.query_devices(index, "input")
            rate = int(self.rate_hz or info["default_samplerate"])
            self.stream = sd.InputStream(device=index, channels=1, samplerate=rate, dtype="float32",
                                         blocksize=int(rate * BLOCK_S), callback=self._callback)
            self.stream.start()
        except sd.PortAudioError as error:
            raise AudioError(f"cannot open input device {self.device!r}: {error}") from error
        except ValueError as error:
            raise AudioError(f"no such input device {self.device!r}: {error}") from error
        self.rate_hz = rate
        self.device_name = info["name"]
        return self

    def _callback(self, indata, frames, time_info, status) -> None:
        if status.input_overflow:
            self.overflows += 1
        self.blocks.put(indata.copy())

    def __enter__(self) -> "Microphone":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.stream is not None:
            try:
                self.stream.stop()
                self.stream.close()
            finally:
                self.stream = None

    def drain(self) -> None:
        """Forget audio recorded so far (e.g. while the robot was speaking)."""
        while True:
            try:
                self.blocks.get_nowait()
            except queue.Empty:
                return

    def chunks(self, stop: threading.Event | None = None) -> Iterator[np.ndarray]:
        """16 kHz mono int16 chunks while the stream runs (until `stop` is set or the caller
        stops iterating)."""
        if self.stream is None:
            raise AudioError("the microphone is not open")
        stream = ChunkStream(self.rate_hz)
        while stop is None or not stop.is_set():
            try:
                block = self.blocks.get(timeout=STALL_TIMEOUT_S)
            except queue.Empty:
                raise AudioError(f"no audio from input device {self.device_name!r} for "
                                 f"{STALL_TIMEOUT_S:.0f} s") from None
            yield from stream.push(block)


@dataclass(frozen=True)
class Calibration:
    """Levels measured by `calibrate()`, in dBFS; `suggested` are VAD settings for this room."""

    seconds: float
    floor_dbfs: float  # 20th percentile of the chunk levels: the steady background
    median_dbfs: float
    p95_dbfs: float

    def suggested_min_level_dbfs(self) -> float:
        return round(self.p95_dbfs + 3.0, 1)


def calibrate(mic: Microphone, seconds: float = 3.0) -> Calibration:
    """Record `seconds` of (supposedly quiet) room sound and measure its level."""
    levels = []
    for chunk in mic.chunks():
        levels.append(chunk_energy_dbfs(chunk))
        if len(levels) * CHUNK_S >= seconds:
            break
    values = np.array(levels)
    return Calibration(seconds=len(levels) * CHUNK_S,
                       floor_dbfs=round(float(np.percentile(values, 20)), 1),
                       median_dbfs=round(float(np.median(values)), 1),
                       p95_dbfs=round(float(np.percentile(values, 95)), 1))
