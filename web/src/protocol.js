// The client protocol, browser side: the mirror of encoder/protocol.py (documented there).
// Pure functions over strings and ArrayBuffers, so they are tested in Node without a browser.

export const VERSION = 1;
export const CLOSE_BAD_TOKEN = 4401; // the encoder refused the token (or no hello came first)
export const CLOSE_SESSION_ENDED = 4410; // the session is over: do not reconnect
export const MAX_SIDE = 8192; // pixels of an eye, as the encoder bounds them
export const VIDEO_HEADER_BYTES = 32; // "IXRV" u8 flags, 3 pad, u32 index, u64 pose_seq, f64 client ms, u32 length

/** Matrices go up as 16 numbers, column-major, as WebXR and three.js keep them. */
const list = (m) => Array.from(m, (v) => +v);

/** depth: ask for each frame's depth (the page reprojects with it: reproject.js). */
export function hello(token, eyes, stats = true, depth = true) {
  return JSON.stringify({
    type: 'hello', version: VERSION, token, stats, depth,
    eyes: eyes.map((e) => ({ viewport: list(e.viewport), projection: list(e.projection) })),
  });
}

export function pose(seq, t, eyeMatrices) {
  return JSON.stringify({ type: 'pose', seq, t, eyes: eyeMatrices.map(list) });
}

export function keyframe() {
  return '{"type":"keyframe"}';
}

export class ProtocolError extends Error {}

/** One binary video message: the frame index, key flag, the pose it was rendered for, the H.264 access unit. */
export function parseVideo(buffer) {
  if (!(buffer instanceof ArrayBuffer) || buffer.byteLength < VIDEO_HEADER_BYTES) {
    throw new ProtocolError('video packet truncated');
  }
  const v = new DataView(buffer);
  const magic = String.fromCharCode(v.getUint8(0), v.getUint8(1), v.getUint8(2), v.getUint8(3));
  const length = v.getUint32(28, true);
  if (magic !== 'IXRV' || buffer.byteLength !== VIDEO_HEADER_BYTES + length) {
    throw new ProtocolError('not a video packet, or its length is wrong');
  }
  return {
    key: (v.getUint8(4) & 1) === 1,
    own: (v.getUint8(4) & 2) === 2, // rendered for this client's pose (not another viewer's)
    index: v.getUint32(8, true),
    poseSeq: Number(v.getBigUint64(12, true)),
    clientMs: v.getFloat64(20, true),
    data: new Uint8Array(buffer, VIDEO_HEADER_BYTES, length),
  };
}

/** One text message from the encoder, checked enough that the rest of the client can trust its fields. */
export function parseServer(text) {
  let m;
  try {
    m = JSON.parse(text);
  } catch {
    throw new ProtocolError('encoder message is not JSON');
  }
  if (m === null || typeof m !== 'object' || typeof m.type !== 'string') {
    throw new ProtocolError('encoder message has no type');
  }
  if (m.type === 'config') {
    // bounded before anything is sized by it: two eyes of 8192 at most (encoder/protocol.py's MAX_SIDE)
    const side = (v) => Number.isInteger(v) && v > 0 && v <= 2 * MAX_SIDE;
    const ok = typeof m.codec === 'string' && side(m.width) && side(m.height) &&
      Number.isInteger(m.eyes) && (m.eyes === 1 || m.eyes === 2) &&
      m.layout === 'side-by-side' && Array.isArray(m.projections) && m.projections.length === m.eyes &&
      m.projections.every((p) => Array.isArray(p) && p.length === 16 && p.every(Number.isFinite));
    if (!ok) throw new ProtocolError('malformed stream config');
  } else if (m.type === 'error') {
    if (typeof m.code !== 'string') throw new ProtocolError('error message without a code');
    m.message = String(m.message ?? m.code);
  }
  return m;
}
