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
      m2pP99Ms: p99(recent.map((r) => r.m2p)) };
  }
}

/** A small text panel: a DOM canvas on the desktop, a head-locked plane in VR. */
export class Hud {
  constructor(camera) {
    this.canvas = document.createElement('canvas');
    this.canvas.width = 512;
    this.canvas.height = 176;
    this.canvas.id = 'hud';
    document.body.appendChild(this.canvas);
    this.texture = new THREE.CanvasTexture(this.canvas);
    this.texture.colorSpace = THREE.SRGBColorSpace;
    this.plane = new THREE.Mesh(new THREE.PlaneGeometry(0.32, 0.11),
      new THREE.MeshBasicMaterial({ map: this.texture, transparent: true, depthTest: false }));
    this.plane.position.set(-0.1, -0.12, -0.6);
    this.plane.renderOrder = 10;
    camera.add(this.plane);
    this.visible = true;
    this.lines = [];
    this.alert = '';
  }

  toggle() {
    this.visible = !this.visible;
  }

  update(summary, state, presenting) {
    const s = summary;
    const f = (v) => (Number.isFinite(v) ? v.toFixed(1) : '–');
    this.lines = [`${s.fps} fps   decode ${f(s.decodeMs)} ms   dropped ${s.dropped}`,
      `motion-to-photon ${f(s.m2pMs)} ms (p99 ${f(s.m2pP99Ms)})`, state];
    const show = this.visible || !!this.alert;
    this.canvas.style.display = show && !presenting ? 'block' : 'none';
    this.plane.visible = show && presenting;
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
