// The depth analyser: a worker of its own, so that a frame's analysis (depthgrid.js, tens of milliseconds
// for a large frame on a headset's CPU) never holds up the session worker's pose timer or socket.
//
// session worker -> here: {levels: [Uint8Array per eye], nx, ny}; here -> session worker: [analysis per eye]

import { analyse } from './depthgrid.js';

self.onmessage = ({ data }) => {
  const out = data.levels.map((l) => analyse(l, data.nx, data.ny));
  self.postMessage(out, out.flatMap((a) => [a.levels.buffer, a.edge.buffer, a.far.buffer, a.farAt.buffer]));
};
