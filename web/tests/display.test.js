// Reprojection geometry: the quad fills the render frustum, and a frame keeps its render orientation.
import assert from 'node:assert/strict';
import { test } from 'node:test';
import * as THREE from 'three';
import { frustumQuad, reprojected } from '../src/display.js';
import { PoseHistory } from '../src/poses.js';

test('the quad corners project to the corners of the screen, asymmetric frusta included', () => {
  const cam = new THREE.PerspectiveCamera();
  cam.projectionMatrix.makePerspective(-0.7, 1.1, 0.9, -0.6, 0.05, 200); // off-axis, as a headset's eyes are
  const g = frustumQuad(cam.projectionMatrix.elements, 0.5, 1);
  const pos = g.getAttribute('position');
  const ndc = [[-1, -1], [1, -1], [1, 1], [-1, 1]];
  for (let i = 0; i < 4; i++) {
    const v = new THREE.Vector3().fromBufferAttribute(pos, i).applyMatrix4(cam.projectionMatrix);
    assert.ok(Math.abs(v.x - ndc[i][0]) < 1e-5 && Math.abs(v.y - ndc[i][1]) < 1e-5, `corner ${i}: ${v.x}, ${v.y}`);
  }
  assert.deepEqual(Array.from(g.getAttribute('uv').array), [0.5, 0, 1, 0, 1, 1, 0.5, 1]);
});

test('a reprojected frame keeps the render rotation and follows the eye position', () => {
  const render = new THREE.Matrix4().makeRotationY(0.3).setPosition(0, 1.6, 0).elements;
  const now = new THREE.Matrix4().makeRotationY(-0.1).setPosition(0.2, 1.5, -1).elements;
  const m = reprojected(render, now);
  const q = new THREE.Quaternion().setFromRotationMatrix(m);
  assert.ok(Math.abs(2 * Math.asin(q.y) - 0.3) < 1e-6);
  assert.deepEqual([m.elements[12], m.elements[13], m.elements[14]], [0.2, 1.5, -1]);
});

test('pose history answers by sequence and forgets what it overwrote', () => {
  const h = new PoseHistory(4);
  for (let s = 0; s < 6; s++) h.add(s, [s]);
  assert.deepEqual(h.get(5), [5]);
  assert.equal(h.get(1), null); // overwritten by 5
  assert.equal(h.get(9), null);
});
