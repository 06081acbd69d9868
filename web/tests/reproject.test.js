// The depth description and the grid, checked without a browser (the shader runs in tests/test_web_client.py).
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { analyse, levelsFromLuma } from '../src/depthgrid.js';
import { fillGrid, gridGeometry, gridLine, usableDepth } from '../src/reproject.js';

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

test('an edge is where inverse depth bends or jumps, never on a slanted plane, and the background reaches under', () => {
  const nx = 24;
  const ny = 6;
  const plane = new Uint8Array(nx * ny).map((_, k) => 10 + 3 * (k % nx)); // a wall seen at a slant: 3 levels a sample
  assert.equal(analyse(plane, nx, ny).edge.reduce((a, b) => a + b), 0, 'a plane has no edge');
  const post = new Uint8Array(nx * ny).fill(3);
  for (let j = 0; j < ny; j++) post.set([35, 68, 68, 68, 68, 35], j * nx + 8); // a post, its sides blurred by video
  const a = analyse(post, nx, ny);
  assert.deepEqual(Array.from(a.edge.slice(0, nx)).join(''), '000000011100111000000000');
  assert.equal(a.far[nx + 10], 3, 'the post middle sees the bars behind within RADIUS');
  assert.equal(a.farAt[nx + 10] % nx < 8 || a.farAt[nx + 10] % nx > 13, true);
  assert.equal(a.far[nx + 2], 3);
});

test('levels come from limited-range luma, clamped, and fill the grid per vertex', () => {
  const luma = (x, y) => [10, 16, 17, 235, 250][(x + y) % 5];
  assert.deepEqual(Array.from(levelsFromLuma(luma, 5, 1, 0)), [0, 0, 1, 219, 219]);
  const small = { top: 8, rows: 2, scale: 4, near: 0.25, levels: 219, samples: [2, 2] };
  const g = gridGeometry(8, 8, small);
  const a = analyse(Uint8Array.from([10, 12, 14, 16]), 2, 2); // a plane
  fillGrid(g, a, small, 8);
  const d = g.getAttribute('depthAt').array;
  assert.deepEqual(Array.from(d.slice(0, 3)), [10, 10, 0], 'the corner vertex reads sample 0');
  assert.deepEqual(Array.from(g.getAttribute('around').array.slice(4 * 5, 4 * 6)), [10, 12, 10, 14]);
});

test('a depth description that would size a huge grid, or that this page cannot read, is not used', () => {
  assert.equal(usableDepth({ ...config, depth: { ...depth, levels: 255 } }), null, 'the page reads 219 levels');
  assert.equal(usableDepth({ ...config, depth: { ...depth, top: 239 } }), null, 'odd rows cannot be copied whole');
  const huge = { width: 16384, height: 16384, eyes: 1,
    depth: { top: 8192, rows: 8192, scale: 1, near: 0.25, levels: 219, samples: [16384, 8192] } };
  assert.equal(usableDepth(huge), null, 'a hundred million vertices');
});

test('a strip of garbage is corrupt depth (drawn by rotation); a scene with edges is not', () => {
  let seed = 7;
  const noise = new Uint8Array(80 * 60).map(() => (seed = (seed * 1103515245 + 12345) % 2 ** 31) % 220);
  assert.equal(analyse(noise, 80, 60).corrupt, true);
  const scene = new Uint8Array(80 * 60).map((_, k) => ((k % 80) > 30 && (k % 80) < 50 ? 68 : 9));
  assert.equal(analyse(scene, 80, 60).corrupt, false);
});
