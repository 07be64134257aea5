"""Speech: push-to-talk recorder, energy VAD, WAV replay, offline Vosk recognition (its hypotheses
go to nlu.ranking) and text-to-speech."""
