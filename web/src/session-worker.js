// The session, off the main thread: the WebSocket, the 10 ms pose timer and the H.264 decoder live here,
// so a busy XR frame loop delays neither the poses going up nor the packets coming in. The main thread
// posts its newest eye poses and gets back decoded frames with the poses they were rendered for.
//
// main -> worker: {type: 'open', url, hello} | {type: 'hello', hello} | {type: 'pose', eyes, t} | {type: 'freeze', on}
// worker -> main: {type: 'config' | 'timing' | 'error', m} | {type: 'state', name, detail}
//                 | {type: 'frame', frame, meta, eyes} | {type: 'unsupported', codec, reason} | {type: 'counters', ...}

import { Connection } from './connection.js';
import { Decoder } from './decoder.js';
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
    post({ type: 'frame', frame, meta, eyes: meta.own ? history.get(meta.poseSeq) : null }, [frame]);
  },
  needKey: requestKey,
  dropped: () => counters.clientDrops++,
  unsupported: (codec, reason) => post({ type: 'unsupported', codec, reason }),
  error: (text) => console.warn('instantxr: decoder error:', text),
});

let conn = null;
function open(url) {
  conn = new Connection(url, {
    hello: () => hello,
    message: (m) => {
      if (m.type === 'config') {
        configured = true;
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
