// The depth description and the grid, checked without a browser (the shader runs in tests/test_web_client.py).
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { gridGeometry, gridLine, usableDepth } from '../src/reproject.js';

// what encoder/depth.py's describe(240, 320) says, for a stereo stream of 2 x 320 x 240 with its strip
const depth = { top: 240, rows: 60, scale: 4, near: 0.25, levels: 219, samples: [80, 60] };
const config = { width: 640, height: 300, eyes: 2, depth };

test('a depth description is used only when every field fits the picture', () => {
  assert.equal(usableDepth(config), depth);
  assert.equal(usableDepth({ ...config, depth: undefined }), null);
  const broken = [{ top: 300 }, { rows: 61 }, { scale: 0 }, { near: -1 }, { near: NaN }, { levels: 256 },
    { samples: [81, 60] }, { samples: [80] }, { samples: '80,60' }, { top: '240' }, { levels: 2.5 }];
  for (const b of broken) assert.equal(usableDepth({ ...config, depth: { ...depth, ...b } }), null, JSON.stringify(b));
  assert.equal(usableDepth({ ...config, depth: 'yes' }), null);
});

test('the grid has a vertex at each sample, where encoder/depth.py read it, and one at each edge', () => {
  const xs = gridLine(10, 3, 4); // samples read pixels 2, 6, 9 of 10
  assert.deepEqual(xs, [[0, 0], [2.5 / 10, 0], [6.5 / 10, 1], [9.5 / 10, 2], [1, 2]]);
  const g = gridGeometry(320, 240, depth);
  assert.equal(g.getAttribute('uv').count, 82 * 62);
  assert.equal(g.getIndex().count, 81 * 61 * 6);
  const s = g.getAttribute('sampleAt');
  assert.equal(Math.max(...s.array), 79);
});
