// What a frame's depth strip says about each sample, worked out once per frame (in the session worker), so
// that the reprojection's vertex shader reads no texture for depth and does per display frame only what
// the head's move changes. Pure functions over typed arrays: tested in Node, and run by the benchmark.

export const BEND = 6; // levels: a bend or jump in inverse depth beyond H.264's noise (a level or two)
export const CORRUPT = 0.95; // edges at more than this share of the samples: noise (uniform noise: 0.99-1.0), not depth
// (the room trained for 2 minutes, floaters and all: 0.46-0.89 over 40 of its frames, renderer/bench/reproject.py)
export const RADIUS = 6; // samples: how far under a near object the background layer reaches (a wider gap stretches)

/** Levels of one eye's samples (nx x ny, rows first) from the strip's luma rows: limited-range video puts
 * level L at luma 16 + L (encoder/depth.py). `luma(x, y)` reads the strip's pixel. */
export function levelsFromLuma(luma, nx, ny, x0) {
  const out = new Uint8Array(nx * ny);
  for (let j = 0; j < ny; j++) {
    for (let i = 0; i < nx; i++) out[j * nx + i] = Math.min(Math.max(luma(x0 + i, j) - 16, 0), 219);
  }
  return out;
}

/**
 * Per sample: its level, whether it is an edge's (inverse depth bends, as a plane's never does however
 * slanted, or jumps by a third, as a ramp that video blurred from a step does), and the farthest level
 * RADIUS samples around along 8 directions with where it is (the background layer's depth and colour).
 * `corrupt`: edges nearly everywhere, as a strip of garbage (a broken renderer, a corrupt picture) has,
 * where a real scene's depth breaks along lines: such a frame is drawn by rotation, never as a torn mesh.
 */
export function analyse(levels, nx, ny, bend = BEND, radius = RADIUS) {
  const n = nx * ny;
  const edge = new Uint8Array(n);
  const far = new Uint8Array(n);
  const farAt = new Int32Array(n);
  const at = (i, j) => levels[Math.min(Math.max(j, 0), ny - 1) * nx + Math.min(Math.max(i, 0), nx - 1)];
  for (let j = 0; j < ny; j++) {
    for (let i = 0; i < nx; i++) {
      const k = j * nx + i;
      const l = levels[k];
      const b = Math.max(Math.abs(at(i - 1, j) + at(i + 1, j) - 2 * l), Math.abs(at(i, j - 1) + at(i, j + 1) - 2 * l),
        Math.abs(at(i - 1, j - 1) + at(i + 1, j + 1) - 2 * l), Math.abs(at(i + 1, j - 1) + at(i - 1, j + 1) - 2 * l));
      const jump = Math.max(Math.abs(at(i - 1, j) - l), Math.abs(at(i + 1, j) - l), Math.abs(at(i, j - 1) - l),
        Math.abs(at(i, j + 1) - l));
      edge[k] = b > Math.max(bend, 0.2 * l) || jump > Math.max(bend, 0.3 * l) ? 1 : 0;
      let lo = l;
      let loAt = k;
      for (let r = 1; r <= radius; r++) {
        for (let dy = -1; dy <= 1; dy++) {
          for (let dx = -1; dx <= 1; dx++) {
            const x = Math.min(Math.max(i + r * dx, 0), nx - 1);
            const y = Math.min(Math.max(j + r * dy, 0), ny - 1);
            const v = levels[y * nx + x];
            if (v < lo) {
              lo = v;
              loAt = y * nx + x;
            }
          }
        }
      }
      far[k] = lo;
      farAt[k] = loAt;
    }
  }
  return { levels, edge, far, farAt, corrupt: edges(edge) > CORRUPT * n };
}

const edges = (edge) => edge.reduce((a, b) => a + b, 0);

/** The stream's depth description, if it is one this client can use (else null: rotational reprojection). */
export function usableDepth(config) {
  const d = config?.depth;
  const int = (v, lo, hi) => Number.isInteger(v) && v >= lo && v <= hi;
  if (!d || typeof d !== 'object' || !Array.isArray(d.samples) || d.samples.length !== 2) return null;
  const eyeWidth = config.width / config.eyes;
  // levels: this page reads limited-range luma, 219 steps; top and rows even, as 4:2:0 planes copy whole;
  // at most a million samples (a grid of that many vertices is already more than a headset should draw)
  const ok = int(d.scale, 1, 64) && d.levels === 219 && Number.isFinite(d.near) && d.near > 0 &&
    int(d.top, 1, config.height) && int(d.rows, 1, config.height - d.top) && d.top % 2 === 0 && d.rows % 2 === 0 &&
    int(d.samples[0] * d.samples[1], 1, 1 << 20) &&
    int(d.samples[0], 1, Math.ceil(eyeWidth / d.scale)) && int(d.samples[1], 1, Math.min(d.rows, d.top)) &&
    d.samples[0] * config.eyes <= config.width;
  return ok ? d : null;
}
