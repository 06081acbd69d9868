// H.264 decoding with WebCodecs, configured for latency. Delta chunks are only fed after a key frame, so
// a stream joined midway, a decoder error or a dropped chunk waits for the next key frame (asking for
// one) instead of showing garbage.

const MAX_QUEUE = 2; // chunks waiting inside the decoder: more means it is falling behind; drop and resync

export class Decoder {
  /** on: frame(VideoFrame, meta), needKey(reason), dropped(index, reason), unsupported(codec, reason), error(text) */
  constructor(on) {
    this.on = on;
    this.decoder = null;
    this.waitKey = true;
    this.generation = 0; // bumps on every configure: outputs of an older decoder are not shown
    this.meta = new Map(); // chunk timestamp (the frame index) -> what travels with the frame
    this.askedMs = -Infinity; // when a key frame was last asked for
  }

  needKey(reason) {
    if (!this.waitKey) this.ask(reason);
    this.waitKey = true;
  }

  /** Asks for a key frame, and again each second while none comes: a request lost on the way, or one that
   * raced a reconfigure (the key frame arrived before the new decoder was ready), must not freeze the
   * picture for good. */
  ask(reason) {
    this.askedMs = this.now();
    this.on.needKey(reason);
  }

  now() {
    return performance.now();
  }

  async configure({ codec, width, height }) {
    const gen = ++this.generation;
    if (this.decoder && this.decoder.state !== 'closed') this.decoder.close();
    this.decoder = null;
    this.meta.clear();
    this.waitKey = true;
    const config = { codec, codedWidth: width, codedHeight: height, optimizeForLatency: true };
    let support;
    try {
      support = await VideoDecoder.isConfigSupported(config);
    } catch (e) {
      support = { supported: false, error: String(e) };
    }
    if (gen !== this.generation) return;
    if (!support.supported) {
      this.on.unsupported(codec, support.error ?? `this browser cannot decode ${codec}`);
      return;
    }
    const d = new VideoDecoder({
      output: (frame) => {
        const m = this.meta.get(frame.timestamp);
        this.meta.delete(frame.timestamp);
        if (gen !== this.generation || !m) {
          frame.close();
          return;
        }
        m.decodedMs = performance.timeOrigin + performance.now();
        this.on.frame(frame, m);
      },
      error: (e) => {
        if (gen !== this.generation) return;
        this.on.error(String(e?.message ?? e));
        this.decoder = null; // a failed decoder is closed: start a fresh one and wait for a key frame
        this.needKey('decoder error');
        this.configure({ codec, width, height });
      },
    });
    d.configure(config);
    this.decoder = d;
  }

  /** One access unit (Uint8Array, Annex B) with its metadata (index, key, ...). */
  decode(data, m) {
    const d = this.decoder;
    if (!d || d.state !== 'configured' || (this.waitKey && !m.key)) {
      this.on.dropped(m.index, d && d.state === 'configured' ? 'waiting for a key frame' : 'not configured');
      if (this.now() - this.askedMs >= 1000) this.ask('still waiting for a key frame');
      this.waitKey = true;
      return;
    }
    if (!m.key && d.decodeQueueSize > MAX_QUEUE) {
      this.on.dropped(m.index, 'decoder behind');
      this.needKey('decoder behind');
      return;
    }
    this.waitKey = false;
    m.submittedMs = performance.timeOrigin + performance.now();
    this.meta.set(m.index, m);
    d.decode(new EncodedVideoChunk({ type: m.key ? 'key' : 'delta', timestamp: m.index, data }));
  }
}
