// Push-to-talk audio: the browser's microphone recorded as PCM at the AudioContext's rate
// through an AudioWorklet, and encoded as a mono 16-bit WAV file for POST /api/audio. The
// server takes any rate, so nothing is resampled here.

export const MAX_UPLOAD_BYTES = 16 * 1024 * 1024;  // the assistant's audio limit
const SPEECH_LEVEL = 0.02;  // RMS of a block that counts as voiced, for the end-of-speech time

/** A WAV file (RIFF, PCM 16-bit, mono) of the float samples in [-1, 1]. */
export function encodeWav(samples, rateHz) {
  const buffer = new ArrayBuffer(44 + samples.length * 2);
  const view = new DataView(buffer);
  const text = (offset, s) => { for (let i = 0; i < s.length; i++) view.setUint8(offset + i, s.charCodeAt(i)); };
  text(0, "RIFF");
  view.setUint32(4, 36 + samples.length * 2, true);
  text(8, "WAVE");
  text(12, "fmt ");
  view.setUint32(16, 16, true);        // fmt chunk size
  view.setUint16(20, 1, true);         // PCM
  view.setUint16(22, 1, true);         // mono
  view.setUint32(24, rateHz, true);
  view.setUint32(28, rateHz * 2, true); // bytes per second
  view.setUint16(32, 2, true);         // block align
  view.setUint16(34, 16, true);        // bits per sample
  text(36, "data");
  view.setUint32(40, samples.length * 2, true);
  for (let i = 0; i < samples.length; i++) {
    const s = Math.max(-1, Math.min(1, samples[i]));
    view.setInt16(44 + i * 2, s < 0 ? s * 0x8000 : s * 0x7fff, true);
  }
  return new Blob([buffer], {type: "audio/wav"});
}

/** The longest recording that fits the upload limit at this rate, in seconds. */
export function maxSeconds(rateHz) {
  return (MAX_UPLOAD_BYTES - 44) / (2 * rateHz);
}

/** Why getUserMedia failed, said so the user can fix it. */
export function microphoneError(error) {
  if (!navigator.mediaDevices || !window.isSecureContext) {
    return "the microphone needs a secure page: open it on http://127.0.0.1 or over https";
  }
  switch (error && error.name) {
    case "NotAllowedError":
    case "SecurityError":
      return "microphone permission refused: allow the microphone for this page in the browser's site settings, then hold the button again";
    case "NotFoundError":
      return "no microphone found: plug one in, then hold the button again";
    case "NotReadableError":
      return "the microphone is busy in another program";
    default:
      return `the microphone could not be opened: ${error && error.message || error}`;
  }
}

/**
 * One push-to-talk recorder. `start()` opens the microphone (it is closed again by `stop()`, so
 * the browser shows it in use only while the button is held); `onLevel(rms)` gets each block's
 * level; `stop()` returns {wav, rateHz, seconds, speechEnd, opened}: speechEnd is the page's
 * clock (Date.now(), ms) when the last voiced block arrived (null when none was), opened when
 * the microphone's stream opened.
 */
export class Recorder {
  constructor({onLevel = () => {}, onLimit = () => {}} = {}) {
    this.onLevel = onLevel;
    this.onLimit = onLimit;
    this.context = null;
    this.recording = false;
  }

  async _context() {
    if (!this.context) {
      this.context = new AudioContext();
      await this.context.audioWorklet.addModule(new URL("./worklet.js", import.meta.url));
    }
    if (this.context.state === "suspended") await this.context.resume();
    return this.context;
  }

  async start() {
    if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
      throw Object.assign(new Error("no getUserMedia"), {name: "SecurityError"});
    }
    this.recording = true;
    this.blocks = [];
    this.frames = 0;
    this.speechEnd = null;
    this.opened = null;
    const context = await this._context();  // first, so that no audio is lost once the stream opens
    this.stream = await navigator.mediaDevices.getUserMedia({audio: {
      channelCount: 1, echoCancellation: false, noiseSuppression: false, autoGainControl: false}});
    this.opened = Date.now();
    if (!this.recording) {  // released while the microphone was opening
      this._close();
      return;
    }
    const limit = Math.floor(maxSeconds(context.sampleRate) * context.sampleRate);
    this.source = context.createMediaStreamSource(this.stream);
    this.node = new AudioWorkletNode(context, "teachbot-recorder");
    this.node.port.onmessage = ({data}) => {
      if (!this.recording) return;
      if (this.frames + data.length > limit) {
        this.recording = false;
        this.onLimit(maxSeconds(context.sampleRate));
        return;
      }
      this.blocks.push(data);
      this.frames += data.length;
      let sum = 0;
      for (let i = 0; i < data.length; i++) sum += data[i] * data[i];
      const rms = Math.sqrt(sum / data.length);
      if (rms >= SPEECH_LEVEL) this.speechEnd = Date.now();
      this.onLevel(rms);
    };
    this.source.connect(this.node);
  }

  _close() {
    if (this.source) this.source.disconnect();
    if (this.node) this.node.port.onmessage = null;
    if (this.stream) for (const track of this.stream.getTracks()) track.stop();
    this.source = this.node = this.stream = null;
  }

  /** Ends the recording; its WAV and what the page measured. */
  stop() {
    this.recording = false;
    this._close();
    const rateHz = this.context ? this.context.sampleRate : 48000;
    const samples = new Float32Array(this.frames || 0);
    let offset = 0;
    for (const block of this.blocks || []) { samples.set(block, offset); offset += block.length; }
    this.blocks = [];
    return {wav: encodeWav(samples, rateHz), rateHz, seconds: samples.length / rateHz,
            speechEnd: this.speechEnd, opened: this.opened};
  }
}
