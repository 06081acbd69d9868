// Reading a decoded frame's depth strip (encoder/depth.py) in the session worker: the luma of its rows, as
// VideoFrame.copyTo gives the Y plane (or packed RGB), or through a canvas where the frame has no readable
// planes (a GPU-only frame), then each eye's levels (depthgrid.js levelsFromLuma).

import { levelsFromLuma } from './depthgrid.js';

let canvas = null; // kept: a frame that needs it needs it every frame

/** Each eye's levels (Uint8Array, nx x ny) from the frame's strip. Throws when it cannot be read. */
export async function readLevels(frame, config, d) {
  const luma = await stripLuma(frame, config.width, d);
  const [nx, ny] = d.samples;
  return Array.from({ length: config.eyes }, (_, e) => levelsFromLuma(luma, nx, ny, e * nx));
}

/** luma(x, y) of the strip's rows, as limited-range video carries it (16 + level). */
async function stripLuma(frame, width, d) {
  const rect = { x: 0, y: d.top, width, height: d.rows }; // all even: 4:2:0 planes copy whole
  const rgb = (px, offset, stride, order) => (x, y) => {
    const p = offset + y * stride + 4 * x;
    const [r, g, b] = order.map((c) => px[p + c]);
    return 16 + Math.round((0.299 * r + 0.587 * g + 0.114 * b) * 219 / 255);
  };
  if (frame.format) {
    const px = new Uint8Array(frame.allocationSize({ rect }));
    const [plane] = await frame.copyTo(px, { rect });
    if (/^(I4|NV12)/.test(frame.format)) return (x, y) => px[plane.offset + y * plane.stride + x];
    if (/^(RGB|BGR)/.test(frame.format)) {
      return rgb(px, plane.offset, plane.stride, frame.format.startsWith('RGB') ? [0, 1, 2] : [2, 1, 0]);
    }
  }
  if (canvas?.width !== width || canvas?.height !== d.rows) canvas = new OffscreenCanvas(width, d.rows);
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  ctx.drawImage(frame, 0, d.top, width, d.rows, 0, 0, width, d.rows);
  return rgb(ctx.getImageData(0, 0, width, d.rows).data, 0, 4 * width, [0, 1, 2]);
}
