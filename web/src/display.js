// The three.js side: each eye's part of the decoded frame, placed for where the eye is now. With the
// stream's depth, a depth-displaced grid mesh at the pose the frame was rendered for (reproject.js: head
// rotation and translation since the render are both undone). Without it (a stream without depth, or a
// depth description this page cannot use), a quad that fills the frustum the frame was rendered with,
// oriented by its render pose and centred on the eye now: rotation is undone, parallax is not.

import * as THREE from 'three';
import { depthMeshes, fillGrid, usableDepth } from './reproject.js';

const DISTANCE = 50; // metres along the render camera's axis; inside every camera's far plane
const LEFT = 1, RIGHT = 2; // three.js WebXR layers: 1 is drawn only to the left eye, 2 only to the right

/** The quad's corners in its camera's frame: the NDC square at z = -DISTANCE through the projection; it
 * shows texture columns u0..u1 and rows v0..v1 (v0 = 0 is the picture's bottom). */
export function frustumQuad(projection, u0, u1, v0 = 0, v1 = 1) {
  const p = projection; // column-major: p[0] = P00, p[5] = P11, p[8] = P02, p[9] = P12
  const x = (ndc) => (DISTANCE * (ndc + p[8])) / p[0];
  const y = (ndc) => (DISTANCE * (ndc + p[9])) / p[5];
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute([
    x(-1), y(-1), -DISTANCE, x(1), y(-1), -DISTANCE, x(1), y(1), -DISTANCE, x(-1), y(1), -DISTANCE], 3));
  g.setAttribute('uv', new THREE.Float32BufferAttribute([u0, v0, u1, v0, u1, v1, u0, v1], 2));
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
    this.grids = []; // per eye [background, main] depth meshes, when the stream carries depth
    this.reprojection = 'depth'; // or 'rotation': tests compare the two on one frozen frame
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

  /** A new stream shape (codec config): per eye a quad showing its part of the frame, and the depth meshes. */
  configure(config) {
    for (const q of [...this.quads, ...this.grids.flat()]) {
      this.scene.remove(q);
      q.geometry.dispose();
      q.material.dispose();
    }
    this.texture?.image?.close?.();
    this.texture?.dispose();
    this.showing = false; // until the first frame of this stream
    this.texture = new THREE.VideoFrameTexture();
    this.texture.colorSpace = THREE.SRGBColorSpace;
    this.texture.generateMipmaps = false;
    this.texture.minFilter = THREE.LinearFilter;
    const n = config.eyes;
    const depth = usableDepth(config);
    if (config.depth && !depth) console.warn('instantxr: the stream\'s depth is not usable; rotational reprojection');
    const v0 = depth ? 1 - depth.top / config.height : 0; // the colour is above the depth strip
    this.quads = config.projections.map((proj, i) => this.add(new THREE.Mesh(frustumQuad(proj, i / n, (i + 1) / n, v0),
      new THREE.MeshBasicMaterial({ map: this.texture, depthTest: false, depthWrite: false }))));
    this.grids = depth ? config.projections.map((proj, i) =>
      depthMeshes(this.texture, config, depth, proj, i).map((m) => this.add(m))) : [];
    this.depth = depth;
    this.eyeWidth = config.width / n;
    this.frameDepth = false;
    this.eyes = n;
  }

  add(mesh) {
    mesh.matrixAutoUpdate = false;
    mesh.frustumCulled = false;
    mesh.visible = false;
    this.scene.add(mesh);
    return mesh;
  }

  /** Per eye the meshes that show the frame now: its depth meshes (when the frame's depth could be read), or
   * its quad. */
  shown() {
    const depth = this.grids.length && this.frameDepth && this.reprojection === 'depth';
    return depth ? this.grids : this.quads.map((q) => [q]);
  }

  /** A decoded frame: shown from the next draw, placed by the pose it was rendered for (null: as is), with
   * its depth's analysis per eye (depthgrid.js; null: rotational reprojection for this frame). */
  show(frame, renderEyes, meta, depth = null) {
    if (!this.texture) {
      frame.close();
      return;
    }
    const old = this.texture.image;
    this.texture.setFrame(frame);
    if (old && old !== frame && old.close) old.close(); // hold only the newest frame
    this.renderEyes = renderEyes;
    this.fresh = meta;
    this.showing = true;
    this.frameDepth = !!depth && depth.length === this.grids.length && !depth.some((a) => a.corrupt);
    if (this.frameDepth) this.grids.forEach(([bg], i) => fillGrid(bg.geometry, depth[i], this.depth, this.eyeWidth));
  }

  /**
   * Place the quads for the eyes as they are now (16-number world-from-eye matrices, one per view drawn):
   * in VR each eye's quad is on that eye's layer; on the desktop only the first eye is drawn.
   */
  place(nowEyes, presenting) {
    const shown = this.shown();
    for (const m of [...this.quads, ...this.grids.flat()]) m.visible = false;
    shown.forEach((meshes, i) => {
      const stereo = presenting && shown.length === 2;
      const now = nowEyes[Math.min(stereo ? i : 0, nowEyes.length - 1)];
      const render = this.renderEyes?.[Math.min(i, this.renderEyes.length - 1)] ?? now;
      for (const m of meshes) {
        m.visible = !!this.showing && (stereo || i === 0);
        m.layers.set(stereo ? (i === 0 ? LEFT : RIGHT) : 0);
        if (meshes === this.grids[i]) m.matrix.fromArray(render); // the render pose, translation and all
        else reprojected(render, now, m.matrix);
        m.matrixWorldNeedsUpdate = true;
      }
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
