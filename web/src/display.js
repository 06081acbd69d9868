// The three.js side: each eye's half of the decoded frame on a quad that fills the frustum the frame was
// rendered with, oriented by the pose it was rendered for and centred on where the eye is now. Head
// rotation since the render is thus undone on the headset (rotational reprojection); translation is not
// (the quad is far away, so parallax is the renderer's job).

import * as THREE from 'three';

const DISTANCE = 50; // metres along the render camera's axis; inside every camera's far plane
const LEFT = 1, RIGHT = 2; // three.js WebXR layers: 1 is drawn only to the left eye, 2 only to the right

/** The quad's corners in its camera's frame: the NDC square at z = -DISTANCE through the projection. */
export function frustumQuad(projection, u0, u1) {
  const p = projection; // column-major: p[0] = P00, p[5] = P11, p[8] = P02, p[9] = P12
  const x = (ndc) => (DISTANCE * (ndc + p[8])) / p[0];
  const y = (ndc) => (DISTANCE * (ndc + p[9])) / p[5];
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute([
    x(-1), y(-1), -DISTANCE, x(1), y(-1), -DISTANCE, x(1), y(1), -DISTANCE, x(-1), y(1), -DISTANCE], 3));
  g.setAttribute('uv', new THREE.Float32BufferAttribute([u0, 0, u1, 0, u1, 1, u0, 1], 2));
  g.setIndex([0, 1, 2, 0, 2, 3]);
  return g;
}

/** Rotation of `render`, translation of `now` (both 16 numbers, column-major world-from-eye). */
export function reprojected(render, now, out = new THREE.Matrix4()) {
  out.fromArray(render);
  out.elements[12] = now[12];
  out.elements[13] = now[13];
  out.elements[14] = now[14];
  return out;
}

export class Display {
  constructor(canvas) {
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: false });
    this.renderer.setPixelRatio(window.devicePixelRatio);
    this.renderer.setSize(window.innerWidth, window.innerHeight, false);
    this.renderer.xr.enabled = true;
    this.renderer.xr.setReferenceSpaceType('local-floor');
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0x111318);
    this.camera = new THREE.PerspectiveCamera(70, window.innerWidth / window.innerHeight, 0.05, 200);
    this.camera.position.set(0, 1.6, 0); // local-floor: standing eye height
    this.scene.add(this.camera);
    this.texture = null;
    this.quads = [];
    this.renderEyes = null; // the eye matrices the shown frame was rendered for
    this.fresh = null; // metadata of a frame set since the last draw
    // Where a teleport would land: a ring on the floor, drawn over the stream.
    this.ring = new THREE.Mesh(new THREE.RingGeometry(0.18, 0.24, 32).rotateX(-Math.PI / 2),
      new THREE.MeshBasicMaterial({ color: 0x7fdcff, depthTest: false, transparent: true, opacity: 0.85 }));
    this.ring.renderOrder = 5;
    this.ring.visible = false;
    this.scene.add(this.ring);
  }

  /** Show the teleport ring at floor point [x, z] (scene metres), or hide it (null). */
  marker(at) {
    this.ring.visible = !!at;
    if (at) this.ring.position.set(at[0], 0.01, at[1]);
  }

  /** A new stream shape (codec config): one quad per eye, each showing its own half of the frame. */
  configure(config) {
    for (const q of this.quads) {
      this.scene.remove(q);
      q.geometry.dispose();
    }
    this.texture?.image?.close?.();
    this.texture?.dispose();
    this.texture = new THREE.VideoFrameTexture();
    this.texture.colorSpace = THREE.SRGBColorSpace;
    this.texture.generateMipmaps = false;
    this.texture.minFilter = THREE.LinearFilter;
    const material = new THREE.MeshBasicMaterial({ map: this.texture, depthTest: false, depthWrite: false });
    const n = config.eyes;
    this.quads = config.projections.map((proj, i) => {
      const q = new THREE.Mesh(frustumQuad(proj, i / n, (i + 1) / n), material);
      q.matrixAutoUpdate = false;
      q.frustumCulled = false;
      q.visible = false; // until the first frame of this stream
      this.scene.add(q);
      return q;
    });
    this.eyes = n;
  }

  /** A decoded frame: shown from the next draw, placed by the pose it was rendered for (null: as is). */
  show(frame, renderEyes, meta) {
    if (!this.texture) {
      frame.close();
      return;
    }
    const old = this.texture.image;
    this.texture.setFrame(frame);
    if (old && old !== frame && old.close) old.close(); // hold only the newest frame
    this.renderEyes = renderEyes;
    this.fresh = meta;
    for (const q of this.quads) q.visible = true;
  }

  /**
   * Place the quads for the eyes as they are now (16-number world-from-eye matrices, one per view drawn):
   * in VR each eye's quad is on that eye's layer; on the desktop only the first eye is drawn.
   */
  place(nowEyes, presenting) {
    this.quads.forEach((q, i) => {
      const stereo = presenting && this.quads.length === 2;
      q.layers.set(stereo ? (i === 0 ? LEFT : RIGHT) : 0);
      if (!stereo && i > 0) q.layers.disableAll();
      const now = nowEyes[Math.min(stereo ? i : 0, nowEyes.length - 1)];
      const render = this.renderEyes?.[Math.min(i, this.renderEyes.length - 1)] ?? now;
      reprojected(render, now, q.matrix);
      q.matrixWorldNeedsUpdate = true;
    });
  }

  draw() {
    this.renderer.render(this.scene, this.camera);
    const shown = this.fresh;
    this.fresh = null;
    return shown;
  }

  resize() {
    this.camera.aspect = window.innerWidth / window.innerHeight;
    this.camera.updateProjectionMatrix();
    if (!this.renderer.xr.isPresenting) this.renderer.setSize(window.innerWidth, window.innerHeight, false);
  }
}
