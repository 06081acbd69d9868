// The HUD's figures: drops from index gaps, motion-to-photon from the echoed clock, stages from the timing.
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { Stats } from '../src/hud.js';

const meta = (index, own = true) => ({ index, own, poseSeq: index, key: false, clientMs: 1000 + index * 33,
  receivedMs: 1060 + index * 33, submittedMs: 1061 + index * 33, decodedMs: 1063 + index * 33 });

test('frames missing between shown indices count as dropped; only our own poses count for latency', () => {
  const s = new Stats();
  for (const i of [0, 1, 2, 5, 6]) s.onShown(meta(i), 1070 + i * 33);
  s.onShown(meta(7, false), 1070 + 7 * 33);
  const sum = s.summary();
  assert.equal(sum.shown, 6);
  assert.equal(sum.dropped, 2);
  assert.equal(sum.m2pMs, 70);
  assert.equal(sum.decodeMs, 2);
  assert.equal(s.records.length, 5, "another viewer's frame is shown but not measured");
});

test("the encoder's timing splits a frame's way into stages", () => {
  const s = new Stats();
  s.onTiming({ index: 3, arrival: 1000 + 3 * 33 + 4, queue_ms: 10, render_ms: 30, renderer_ms: 25, reorder_ms: 1,
    encode_ms: 4, sent: 1055 + 3 * 33 });
  s.onShown(meta(3), 1070 + 3 * 33);
  const r = s.records[0];
  assert.deepEqual([r.poseUp, r.render, r.renderer, r.transfer, r.wait, r.decode, r.display], [4, 30, 25, 5, 1, 2, 7]);
});
