// The recorder's AudioWorklet: posts each block of the first input channel to the page, as it
// comes (128 frames at the AudioContext's rate).
class Recorder extends AudioWorkletProcessor {
  process(inputs) {
    const channel = inputs[0] && inputs[0][0];
    if (channel) this.port.postMessage(channel.slice(0));
    return true;
  }
}

registerProcessor("teachbot-recorder", Recorder);
