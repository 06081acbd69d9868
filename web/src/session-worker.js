// The session, off the main thread: the WebSocket, the 10 ms pose timer and the H.264 decoder live here,
// so a busy XR frame loop delays neither the poses going up nor the packets coming in. The main thread
// posts its newest eye poses and gets back decoded frames with the poses they were rendered for.
//
// A stream with depth: each frame's depth strip is read here (strip.js) and analysed per eye, once per frame,
// in a worker of its own (depth-worker.js: the analysis must not hold up the pose timer), before the frame
// goes to the page. One frame is analysed at a time and one more waits; a newer frame replaces the waiting
// one (which is closed, and counted as dropped), so a slow analysis costs frames, never latency.
//
// main -> worker: {type: 'open', url, hello} | {type: 'hello', hello} | {type: 'pose', eyes, t} | {type: 'freeze', on}
// worker -> main: {type: 'config' | 'timing' | 'error', m} | {type: 'state', name, detail}
//                 | {type: 'frame', frame, meta, eyes, depth} | {type: 'unsupported', codec, reason}
//                 | {type: 'counters', ...}

import { Connection } from './connection.js';
import { Decoder } from './decoder.js';
import { usableDepth } from './depthgrid.js';
import { clock, POSE_INTERVAL_MS, PoseHistory } from './poses.js';
import * as protocol from './protocol.js';
import { readLevels } from './strip.js';

const post = (m, transfer) => self.postMessage(m, transfer ?? []);
const history = new PoseHistory();
const counters = { type: 'counters', posesSent: 0, keyRequests: 0, clientDrops: 0 };
let hello = null;
let latest = null; // { eyes, t } from the main thread's last frame
let configured = false;
let frozen = false; // tests: keep the picture on screen still while the head moves
let seq = 0;
let stream = null; // the config
let layout = null; // its depth description, when usable (read from each frame): checked once per config
let generation = 0; // bumps with every config: a frame analysed for an older stream is not shown
let waiting = null; // the newest decoded frame waiting for the analyser: {frame, meta, eyes, gen}
let analysing = false;
const analyser = new Worker(new URL('./depth-worker.js', import.meta.url), { type: 'module' });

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
    if (!layout) {
      post({ type: 'frame', frame, meta, eyes, depth: null }, [frame]);
      return;
    }
    if (waiting) { // overtaken before its turn
      waiting.frame.close();
      counters.clientDrops++;
    }
    waiting = { frame, meta, eyes, gen: generation };
    analyseNext();
  },
  needKey: requestKey,
  dropped: () => counters.clientDrops++,
  unsupported: (codec, reason) => post({ type: 'unsupported', codec, reason }),
  error: (text) => console.warn('instantxr: decoder error:', text),
});

/** The waiting frame's strip, read here and analysed by the analyser; then the frame goes to the page, if its
 * stream is still the one shown (the page reprojects a frame whose strip cannot be read by rotation). */
async function analyseNext() {
  if (analysing || !waiting) return;
  analysing = true;
  const job = waiting;
  waiting = null;
  let depth = null;
  try {
    const d = layout;
    const levels = await readLevels(job.frame, stream, d);
    depth = await new Promise((resolve) => {
      analyser.onmessage = ({ data }) => resolve(data);
      analyser.onerror = (e) => { // a failed analysis shows the frame by rotation, and the next one is tried
        e.preventDefault();
        resolve(null);
      };
      analyser.postMessage({ levels, nx: d.samples[0], ny: d.samples[1] }, levels.map((l) => l.buffer));
    });
  } catch (e) {
    console.warn('instantxr: the depth strip could not be read:', String(e?.message ?? e));
  }
  if (job.gen === generation) {
    const transfer = depth ? depth.flatMap((a) => [a.levels.buffer, a.edge.buffer, a.far.buffer, a.farAt.buffer]) : [];
    post({ type: 'frame', frame: job.frame, meta: job.meta, eyes: job.eyes, depth }, [job.frame, ...transfer]);
  } else {
    job.frame.close(); // analysed for the stream before the newest config
  }
  analysing = false;
  analyseNext();
}

let conn = null;
function open(url) {
  conn = new Connection(url, {
    hello: () => hello,
    message: (m) => {
      if (m.type === 'config') {
        configured = true;
        stream = m;
        layout = usableDepth(m);
        generation++;
        waiting?.frame.close();
        waiting = null;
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
