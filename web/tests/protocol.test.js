// The browser half of the client protocol, against bytes laid out as encoder/protocol.py documents them.
import assert from 'node:assert/strict';
import { test } from 'node:test';
import * as p from '../src/protocol.js';
import { backoffMs } from '../src/connection.js';

function packet({ flags = 1, index = 41, seq = 7, ms = 1234.5, payload = [0, 0, 0, 1, 0x67] } = {}) {
  const buf = new ArrayBuffer(p.VIDEO_HEADER_BYTES + payload.length);
  const v = new DataView(buf);
  [...'IXRV'].forEach((c, i) => v.setUint8(i, c.charCodeAt(0)));
  v.setUint8(4, flags);
  v.setUint32(8, index, true);
  v.setBigUint64(12, BigInt(seq), true);
  v.setFloat64(20, ms, true);
  v.setUint32(28, payload.length, true);
  new Uint8Array(buf, p.VIDEO_HEADER_BYTES).set(payload);
  return buf;
}

test('a video packet parses to its fields and payload', () => {
  const m = p.parseVideo(packet({ flags: 3, index: 2 ** 32 - 1, seq: 2 ** 40, ms: 1797085306216.25 }));
  assert.deepEqual([m.key, m.own, m.index, m.poseSeq, m.clientMs], [true, true, 2 ** 32 - 1, 2 ** 40, 1797085306216.25]);
  assert.deepEqual([...m.data], [0, 0, 0, 1, 0x67]);
  const d = p.parseVideo(packet({ flags: 0 }));
  assert.deepEqual([d.key, d.own], [false, false]);
});

test('truncated, padded or foreign packets are protocol errors', () => {
  const good = packet();
  assert.throws(() => p.parseVideo(good.slice(0, 20)), p.ProtocolError);
  assert.throws(() => p.parseVideo(good.slice(0, good.byteLength - 1)), p.ProtocolError);
  const bad = packet();
  new DataView(bad).setUint8(0, 0x58);
  assert.throws(() => p.parseVideo(bad), p.ProtocolError);
  assert.throws(() => p.parseVideo('text'), p.ProtocolError);
});

test('hello and pose carry column-major matrices as plain numbers', () => {
  const proj = Float32Array.from({ length: 16 }, (_, i) => i);
  const h = JSON.parse(p.hello('tok', [{ viewport: [0, 0, 320, 360], projection: proj }]));
  assert.deepEqual(h, { type: 'hello', version: 1, token: 'tok', stats: true, depth: true,
    eyes: [{ viewport: [0, 0, 320, 360], projection: [...Array(16).keys()] }] });
  const eye = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0.03, 1.6, 0, 1];
  assert.deepEqual(JSON.parse(p.pose(5, 12.5, [eye, eye])), { type: 'pose', seq: 5, t: 12.5, eyes: [eye, eye] });
});

test('server messages are checked before the client trusts them', () => {
  const ok = { type: 'config', codec: 'avc1.42C01F', width: 640, height: 360, layout: 'side-by-side', eyes: 2,
    projections: [Array(16).fill(0), Array(16).fill(0)] };
  assert.equal(p.parseServer(JSON.stringify(ok)).eyes, 2);
  for (const bad of [{ ...ok, eyes: 3 }, { ...ok, width: -1 }, { ...ok, projections: [[1]] }, { ...ok, codec: 5 }]) {
    assert.throws(() => p.parseServer(JSON.stringify(bad)), p.ProtocolError);
  }
  assert.throws(() => p.parseServer('{'), p.ProtocolError);
  assert.throws(() => p.parseServer('[]'), p.ProtocolError);
  assert.equal(p.parseServer('{"type":"error","code":"bad-token"}').message, 'bad-token');
});

test('reconnect backoff doubles from 0.25 s to at most 8 s, with jitter', () => {
  assert.deepEqual([0, 1, 2, 5, 6, 12].map((a) => backoffMs(a, () => 1)), [250, 500, 1000, 8000, 8000, 8000]);
  assert.equal(backoffMs(0, () => 0), 125);
});

test('a config larger than two eyes of 8192 is refused before anything is sized by it', () => {
  const big = { type: 'config', codec: 'avc1.42C01F', width: 1e9, height: 360, layout: 'side-by-side', eyes: 1,
    projections: [Array(16).fill(0)] };
  assert.throws(() => p.parseServer(JSON.stringify(big)), p.ProtocolError);
});
