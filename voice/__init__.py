"""Speech input: push-to-talk recorder, energy VAD, WAV replay and offline Vosk recognition."""
