"""PortAudio, the one door to sound devices: the recorder (input) and TTS playback (output)."""

from __future__ import annotations

from api.errors import AudioError


def portaudio():
    """The sounddevice module, or an AudioError saying what to install."""
    try:
        import sounddevice
    except OSError as error:  # libportaudio2 missing
        raise AudioError(f"PortAudio is not available ({error}); install libportaudio2") from error
    return sounddevice


def devices(direction: str) -> list[dict]:
    """The "input" or "output" devices PortAudio sees: index, name, channels, default rate."""
    key = f"max_{direction}_channels"
    return [{"index": i, "name": d["name"], "channels": d[key],
             "default_rate_hz": d["default_samplerate"]}
            for i, d in enumerate(portaudio().query_devices()) if d[key] > 0]
