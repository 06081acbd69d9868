// What the viewer (and the benchmark) can see of the stream: frames shown per second, decode time,
// dropped frames, motion-to-photon from the echoed client clock, and per frame the time of each stage.

import * as THREE from 'three';

const median = (a) => (a.length ? [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)] : NaN);
const p99 = (a) => (a.length ? [...a].sort((x, y) => x - y)[Math.min(a.length - 1, Math.floor(a.length * 0.99))] : NaN);

export class Stats {
  constructor(keep = 600) {
    this.keep = keep;
    this.shownAt = []; // clock of each frame shown, the last second or so
    this.records = []; // per frame shown: index, stage times (ms)
    this.timing = new Map(); // frame index -> the encoder's timing message
    this.lastIndex = -1;
    this.dropped = 0; // frames issued but never shown here: skipped by the encoder, dropped or overtaken
    this.shown = 0;
    this.clientDrops = 0;
    this.corrected = []; // per display frame: ms from the head pose it was corrected for to its draw submitted
  }

  /** A display frame drew the newest frame reprojected for the head pose read `ms` earlier in that frame. */
  onDrawn(ms) {
    this.corrected.push(ms);
    if (this.corrected.length > 600) this.corrected.shift();
  }

  onTiming(m) {
    this.timing.set(m.index, m);
    if (this.timing.size > 256) this.timing.delete(this.timing.keys().next().value);
  }

  /** A frame reached the screen at `now` (clock ms); meta carries its way here (see main.js). */
  onShown(meta, now) {
    this.shown++;
    if (this.lastIndex >= 0 && meta.index > this.lastIndex + 1) this.dropped += meta.index - this.lastIndex - 1;
    this.lastIndex = Math.max(this.lastIndex, meta.index);
    this.shownAt.push(now);
    while (this.shownAt.length && now - this.shownAt[0] > 1000) this.shownAt.shift();
    if (!meta.own) return; // another viewer's pose drove this frame: its latency is not ours to measure
    const r = { index: meta.index, poseSeq: meta.poseSeq, m2p: now - meta.clientMs,
      decode: meta.decodedMs - meta.submittedMs, display: now - meta.decodedMs, key: meta.key };
    const t = this.timing.get(meta.index);
    if (t) {
      Object.assign(r, { poseUp: t.arrival - meta.clientMs, queue: t.queue_ms, render: t.render_ms,
        renderer: t.renderer_ms, reorder: t.reorder_ms, encode: t.encode_ms,
        transfer: meta.receivedMs - t.sent, wait: meta.submittedMs - meta.receivedMs });
    }
    this.records.push(r);
    if (this.records.length > this.keep) this.records.shift();
  }

  summary() {
    const recent = this.records.slice(-120);
    return { fps: this.shownAt.length, shown: this.shown, dropped: this.dropped, clientDrops: this.clientDrops,
      decodeMs: median(recent.map((r) => r.decode)), m2pMs: median(recent.map((r) => r.m2p)),
      m2pP99Ms: p99(recent.map((r) => r.m2p)), correctedMs: median(this.corrected.slice(-120)) };
  }
}

/** A small text panel: a DOM canvas on the desktop, a head-locked plane in VR. */
export class Hud {
  /** The figures on the desktop page (H), and in VR on a plane anchored in the scene, off until asked for
   * (squeeze): a head-locked panel follows every turn of the head, which is uncomfortable to stand in. */
  constructor(scene) {
    this.canvas = document.createElement('canvas');
    this.canvas.width = 512;
    this.canvas.height = 176;
    this.canvas.id = 'hud';
    document.body.appendChild(this.canvas);
    this.texture = new THREE.CanvasTexture(this.canvas);
    this.texture.colorSpace = THREE.SRGBColorSpace;
    this.plane = new THREE.Mesh(new THREE.PlaneGeometry(0.32, 0.11),
      new THREE.MeshBasicMaterial({ map: this.texture, transparent: true, depthTest: false }));
    this.plane.renderOrder = 10;
    this.plane.visible = false;
    scene.add(this.plane);
    this.visible = true; // on the desktop page
    this.inVR = false; // in VR: off until asked for
    this.anchored = false;
    this.lines = [];
    this.alert = '';
  }

  /** H on the desktop, squeeze in VR. head: the viewer's 16-number matrix in the scene (VR). */
  toggle(presenting, head) {
    if (!presenting) {
      this.visible = !this.visible;
      return;
    }
    this.inVR = !this.inVR;
    if (this.inVR && head) this.anchor(head);
  }

  /** Stand the plane 0.7 m ahead of the head along its heading, a little below the eyes, facing it. */
  anchor(head) {
    const fx = -head[8], fz = -head[10];
    const n = Math.hypot(fx, fz) || 1;
    const eye = [head[12], head[13] - 0.15, head[14]];
    this.plane.position.set(eye[0] + (0.7 * fx) / n, eye[1], eye[2] + (0.7 * fz) / n);
    this.plane.lookAt(...eye);
    this.anchored = true;
  }

  update(summary, state, presenting, head) {
    const s = summary;
    const f = (v) => (Number.isFinite(v) ? v.toFixed(1) : '–');
    this.lines = [`${s.fps} fps   decode ${f(s.decodeMs)} ms   dropped ${s.dropped}`,
      `motion-to-photon ${f(s.m2pMs)} ms (p99 ${f(s.m2pP99Ms)})`, state];
    this.canvas.style.display = (this.visible || this.alert) && !presenting ? 'block' : 'none';
    if (presenting && this.alert && this.alert !== this.alerted && head) { // an error is shown in VR unasked,
      this.alerted = this.alert; // where one looks, once: squeezing then puts it away
      this.inVR = true;
      this.anchor(head);
    }
    this.plane.visible = presenting && this.inVR && this.anchored;
    const g = this.canvas.getContext('2d');
    g.clearRect(0, 0, this.canvas.width, this.canvas.height);
    g.fillStyle = 'rgba(0, 0, 0, 0.6)';
    g.fillRect(0, 0, this.canvas.width, this.canvas.height);
    g.font = '22px monospace';
    g.fillStyle = '#e8e8e8';
    this.lines.forEach((l, i) => g.fillText(l, 14, 40 + i * 40));
    if (this.alert) {
      g.fillStyle = '#ff8a80';
      g.fillText(this.alert, 14, 160);
    }
    this.texture.needsUpdate = true;
  }
}
