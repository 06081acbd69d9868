// Where the eyes are: the poses sent up (kept by sequence number, so a frame can be placed by the pose it
// was rendered for) and the desktop stand-in for a headset (drag to look, WASD to walk).

export const POSE_INTERVAL_MS = 10;

/** Epoch milliseconds with sub-millisecond resolution: the clock the encoder echoes back. */
export const clock = () => performance.timeOrigin + performance.now();

/** The last `size` poses sent, by sequence number (a frame rendered for an older pose is shown unplaced). */
export class PoseHistory {
  constructor(size = 8192) {
    this.size = size;
    this.seqs = new Float64Array(size).fill(-1);
    this.eyes = new Array(size);
  }

  add(seq, eyes) {
    const i = seq % this.size;
    this.seqs[i] = seq;
    this.eyes[i] = eyes;
  }

  get(seq) {
    const i = seq % this.size;
    return this.seqs[i] === seq ? this.eyes[i] : null;
  }
}

/** Mouse (or touch) drag turns, WASD / arrows walk on the floor plane, Q/E go down and up. */
export class DesktopControls {
  constructor(camera, element, speed = 1.5) {
    this.camera = camera;
    this.speed = speed;
    this.yaw = 0;
    this.pitch = 0;
    this.keys = new Set();
    this.touched = false; // the viewer has moved: a start view from the session no longer applies
    let drag = null;
    element.addEventListener('pointerdown', (e) => {
      drag = { x: e.clientX, y: e.clientY };
      this.touched = true;
      element.setPointerCapture?.(e.pointerId);
    });
    element.addEventListener('pointerup', () => (drag = null));
    element.addEventListener('pointermove', (e) => {
      if (!drag) return;
      this.turn((e.clientX - drag.x) * 0.004, (e.clientY - drag.y) * 0.004);
      drag = { x: e.clientX, y: e.clientY };
    });
    window.addEventListener('keydown', (e) => {
      this.keys.add(e.code);
      this.touched ||= e.code !== 'KeyH';
    });
    window.addEventListener('keyup', (e) => this.keys.delete(e.code));
    window.addEventListener('blur', () => this.keys.clear());
  }

  /** Stand at position (XR metres) looking along yaw (about +y, from -z) and pitch (up), radians. */
  place(position, yaw, pitch) {
    this.camera.position.fromArray(position);
    this.yaw = yaw;
    this.pitch = pitch;
  }

  /** Turn right by dx and down by dy radians (what dragging the view to the left and up does). */
  turn(dx, dy) {
    this.yaw -= dx;
    this.pitch = Math.max(-1.5, Math.min(1.5, this.pitch - dy));
  }

  update(dt) {
    const k = this.keys;
    const fwd = (k.has('KeyW') || k.has('ArrowUp') ? 1 : 0) - (k.has('KeyS') || k.has('ArrowDown') ? 1 : 0);
    const side = (k.has('KeyD') || k.has('ArrowRight') ? 1 : 0) - (k.has('KeyA') || k.has('ArrowLeft') ? 1 : 0);
    const up = (k.has('KeyE') ? 1 : 0) - (k.has('KeyQ') ? 1 : 0);
    const step = this.speed * Math.min(dt, 0.1);
    const s = Math.sin(this.yaw), c = Math.cos(this.yaw);
    const p = this.camera.position;
    p.x += step * (-s * fwd + c * side);
    p.z += step * (-c * fwd - s * side);
    p.y += step * up;
    this.camera.rotation.set(this.pitch, this.yaw, 0, 'YXZ');
    this.camera.updateMatrixWorld();
  }
}
