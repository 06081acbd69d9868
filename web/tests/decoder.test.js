// The decoder's recovery: while it waits for a key frame it keeps asking, once a second. Node has no
// WebCodecs, so a stand-in VideoDecoder takes the chunks; what is tested is when the page asks for a key.
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { Decoder } from '../src/decoder.js';

class FakeVideoDecoder {
  static async isConfigSupported() {
    return { supported: true };
  }
  constructor({ output }) {
    this.output = output;
    this.state = 'unconfigured';
    this.decodeQueueSize = 0;
  }
  configure() {
    this.state = 'configured';
  }
  decode() {}
  close() {
    this.state = 'closed';
  }
}
globalThis.VideoDecoder = FakeVideoDecoder;
globalThis.EncodedVideoChunk = class {
  constructor(init) {
    Object.assign(this, init);
  }
};

function decoderAt(clock) {
  const asked = [];
  const d = new Decoder({ frame: () => {}, needKey: (r) => asked.push(r), dropped: () => {}, unsupported: () => {},
    error: () => {} });
  d.now = () => clock.ms;
  return { d, asked };
}

const packet = (index, key) => [new Uint8Array(4), { index, key }];

test('a key frame that raced the decoder being configured is asked for again, once a second', async () => {
  const clock = { ms: 0 };
  const { d, asked } = decoderAt(clock);
  const configuring = d.configure({ codec: 'avc1.42e01f', width: 64, height: 64 });
  d.decode(...packet(1, true)); // arrives while isConfigSupported is still pending: lost
  await configuring;
  for (let i = 2; i < 40; i++) {
    clock.ms = i * 33;
    d.decode(...packet(i, false)); // deltas, useless without that key frame
  }
  assert.equal(asked.length, 2, `asked ${asked.length} times in 1.3 s: ${asked}`); // at 0 ms and after 1 s
  d.decode(...packet(40, true));
  clock.ms = 5000;
  d.decode(...packet(41, false));
  assert.equal(asked.length, 2, 'a key frame came: no more asking');
});

test('a key request lost on the way is repeated while deltas keep coming', async () => {
  const clock = { ms: 0 };
  const { d, asked } = decoderAt(clock);
  await d.configure({ codec: 'avc1.42e01f', width: 64, height: 64 });
  d.decode(...packet(1, true));
  d.needKey('decoder behind'); // asked once; suppose that request never reached the encoder
  for (let i = 2; i < 100; i++) {
    clock.ms = i * 33;
    d.decode(...packet(i, false));
  }
  assert.ok(asked.length >= 3 && asked.length <= 4, `asked ${asked.length} times in 3.3 s`);
});
