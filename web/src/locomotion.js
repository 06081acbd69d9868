// Moving about in VR without walking: the left thumbstick glides over the floor where the head looks, the
// right one turns in 30-degree snaps about the head. Both move the rig: where local-floor's origin stands in
// the scene. The page reads poses in an offset reference space made from the rig, so every pose it shows and
// sends is the head's pose in the scene after the move.

const DEAD_ZONE = 0.2; // thumbstick travel ignored (sticks rest a little off centre)
const MAX_FRAME_S = 0.25; // a frame's share of the glide at most: a stall (a page in the background) is no leap
const SNAP_AT = 0.7; // a turn snaps when the stick passes this, and again only after it has come back

export class Locomotion {
  constructor(speed = 1.5, snapDeg = 30) {
    this.speed = speed; // metres per second at full stick
    this.snap = (snapDeg * Math.PI) / 180;
    this.x = 0;
    this.z = 0;
    this.yaw = 0; // the rig: local-floor's origin at (x, 0, z) in the scene, turned by yaw about +y
    this.armed = true; // the right stick has come back to centre since the last snap
    this.glided = 0; // seconds of full-stick glide so far (what tests compare the distance with)
  }

  /** Stand the rig at (x, z), turned by yaw (radians about +y, from -z). */
  place(x, z, yaw) {
    Object.assign(this, { x, z, yaw });
  }

  /** Apply one frame's sticks (a frame counts for MAX_FRAME_S at most: after a stall, no leap).
   * head: [x, z, yaw] of the head in the scene. -> whether the rig moved. */
  update(sticks, head, dt) {
    let moved = false;
    const [lx, ly] = sticks.left ?? [0, 0];
    const mag = Math.hypot(lx, ly);
    if (mag > DEAD_ZONE && Number.isFinite(head[2])) { // forward: the stick pushed away, along the heading
      const share = Math.min(1, (mag - DEAD_ZONE) / (1 - DEAD_ZONE)); // of full speed
      const t = Math.min(dt, MAX_FRAME_S);
      this.glided += t * share;
      const step = (this.speed * t * share) / mag;
      const s = Math.sin(head[2]), c = Math.cos(head[2]);
      this.x += step * (-s * -ly + c * lx);
      this.z += step * (-c * -ly - s * lx);
      moved = true;
    }
    const rx = (sticks.right ?? [0, 0])[0];
    if (Math.abs(rx) < DEAD_ZONE) this.armed = true;
    if (this.armed && Math.abs(rx) > SNAP_AT) {
      this.turnAbout(head[0], head[1], rx > 0 ? -this.snap : this.snap); // stick right: turn right
      this.armed = false;
      moved = true;
    }
    return moved;
  }

  /** Turn the rig by a about +y, keeping the scene point (px, pz) (the head) where it is. */
  turnAbout(px, pz, a) {
    const s = Math.sin(a), c = Math.cos(a);
    const dx = this.x - px, dz = this.z - pz;
    this.x = px + c * dx + s * dz;
    this.z = pz - s * dx + c * dz;
    this.yaw += a;
  }

  /** Move the rig so the head, now at (hx, hz), stands over the floor point (tx, tz). */
  teleport(head, tx, tz) {
    this.x += tx - head[0];
    this.z += tz - head[1];
  }

  /** The transform getOffsetReferenceSpace takes: the inverse of "stand at (x, 0, z) turned by yaw". */
  offset() {
    const c = Math.cos(this.yaw), s = Math.sin(this.yaw);
    return { position: { x: -(this.x * c - this.z * s), y: 0, z: -(this.x * s + this.z * c) },
      orientation: { x: 0, y: -Math.sin(this.yaw / 2), z: 0, w: Math.cos(this.yaw / 2) } };
  }
}

/** Where a ray (origin o, direction d, scene metres) meets the floor (y = 0) ahead, within reach; or null. */
export function floorHit(o, d, reach = 10) {
  if (d[1] > -1e-3) return null; // level or upwards: it never comes down
  const t = -o[1] / d[1];
  if (t <= 0 || t > reach) return null;
  return [o[0] + t * d[0], o[2] + t * d[2]];
}

/** Each hand's thumbstick [x, y] from the XR input sources (xr-standard mapping: axes 2 and 3). */
export function sticks(inputSources) {
  const out = {};
  for (const src of inputSources ?? []) {
    const a = src.gamepad?.axes;
    if (src.handedness === 'left' || src.handedness === 'right') {
      if (a && a.length >= 4) out[src.handedness] = [a[2], a[3]];
    }
  }
  return out;
}
