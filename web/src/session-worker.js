// The session, off the main thread: the WebSocket, the 10 ms pose timer and the H.264 decoder live here,
// so a busy XR frame loop delays neither the poses going up nor the packets coming in. The main thread
// posts its newest eye poses and gets back decoded frames with the poses they were rendered for.
//
// A stream with depth: each frame's depth strip is read here (the Y plane of the strip's rows) and analysed
// per eye (depthgrid.js), once per frame, before the frame goes to the page.
//
// main -> worker: {type: 'open', url, hello} | {type: 'hello', hello} | {type: 'pose', eyes, t} | {type: 'freeze', on}
// worker -> main: {type: 'config' | 'timing' | 'error', m} | {type: 'state', name, detail}
//                 | {type: 'frame', frame, meta, eyes, depth} | {type: 'unsupported', codec, reason}
//                 | {type: 'counters', ...}

import { Connection } from './connection.js';
import { Decoder } from './decoder.js';
import { analyse, levelsFromLuma, usableDepth } from './depthgrid.js';
import { clock, POSE_INTERVAL_MS, PoseHistory } from './poses.js';
import * as protocol from './protocol.js';

const post = (m, transfer) => self.postMessage(m, transfer ?? []);
const history = new PoseHistory();
const counters = { type: 'counters', posesSent: 0, keyRequests: 0, clientDrops: 0 };
let hello = null;
let latest = null; // { eyes, t } from the main thread's last frame
let configured = false;
let frozen = false; // tests: keep the picture on screen still while the head moves
let seq = 0;
let stream = null; // the config: its depth, when usable, is read from each frame
let strips = Promise.resolve(); // frames wait here for their strip, in order

function requestKey() {
  counters.keyRequests++;
  conn.send(protocol.keyframe());
  post(counters); // now, not at the next 250 ms report: the page (and its tests) see it with the frame it brings
}

const decoder = new Decoder({
  frame: (frame, meta) => {
    if (frozen) {
      frame.close();
      return;
    }
    // Placed by the pose it was rendered for, when that pose was ours (else shown as it is).
    const eyes = meta.own ? history.get(meta.poseSeq) : null;
    const config = stream;
    strips = strips.then(() => readDepth(frame, config)).then((depth) => {
      const transfer = depth ? depth.flatMap((a) => [a.levels.buffer, a.edge.buffer, a.far.buffer, a.farAt.buffer]) : [];
      post({ type: 'frame', frame, meta, eyes, depth }, [frame, ...transfer]);
    });
  },
  needKey: requestKey,
  dropped: () => counters.clientDrops++,
  unsupported: (codec, reason) => post({ type: 'unsupported', codec, reason }),
  error: (text) => console.warn('instantxr: decoder error:', text),
});

/** Each eye's depth analysis from the frame's strip, or null (no depth in this stream, or unreadable here:
 * the page then reprojects this frame by rotation). */
async function readDepth(frame, config) {
  const d = usableDepth(config);
  if (!d) return null;
  try {
    const luma = await stripLuma(frame, config.width, d);
    const [nx, ny] = d.samples;
    return Array.from({ length: config.eyes }, (_, e) => analyse(levelsFromLuma(luma, nx, ny, e * nx), nx, ny));
  } catch (e) {
    console.warn('instantxr: the depth strip could not be read:', String(e?.message ?? e));
    return null;
  }
}

/** luma(x, y) of the strip's rows, as limited-range video carries it (16 + level). */
async function stripLuma(frame, width, d) {
  const rect = { x: 0, y: d.top, width, height: d.rows };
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
  const canvas = new OffscreenCanvas(width, d.rows); // a frame with no readable planes (GPU-only): draw it
  const ctx = canvas.getContext('2d');
  ctx.drawImage(frame, 0, d.top, width, d.rows, 0, 0, width, d.rows);
  return rgb(ctx.getImageData(0, 0, width, d.rows).data, 0, 4 * width, [0, 1, 2]);
}

let conn = null;
function open(url) {
  conn = new Connection(url, {
    hello: () => hello,
    message: (m) => {
      if (m.type === 'config') {
        configured = true;
        stream = m;
        decoder.configure(m);
      }
      post({ type: m.type, m });
    },
    video: (packet) => {
      if (frozen) return;
      decoder.decode(packet.data, { index: packet.index, key: packet.key, own: packet.own, poseSeq: packet.poseSeq,
        clientMs: packet.clientMs, receivedMs: clock() });
    },
    state: (name, detail) => {
      if (name !== 'open') configured = false;
      post({ type: 'state', name, detail });
    },
  });
  conn.open();
}

setInterval(() => {
  if (!latest || !configured) return;
  if (conn.send(protocol.pose(seq, latest.t, latest.eyes))) {
    history.add(seq, latest.eyes);
    seq++;
    counters.posesSent++;
  }
}, POSE_INTERVAL_MS);
setInterval(() => post(counters), 250);

self.onmessage = ({ data }) => {
  if (data.type === 'pose') {
    latest = data;
  } else if (data.type === 'hello') {
    hello = data.hello;
    conn?.send(hello);
  } else if (data.type === 'open') {
    hello = data.hello;
    open(data.url);
  } else if (data.type === 'freeze') {
    if (frozen && !data.on) decoder.needKey('resumed after a gap'); // the packets skipped meanwhile are gone
    frozen = data.on;
  }
};
