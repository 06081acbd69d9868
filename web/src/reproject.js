// Depth reprojection, as CloudXR.js does it: each eye's frame is a grid mesh with a vertex per depth sample
// (encoder/depth.py's strip under the colour), pushed out to that depth and placed by the pose the frame
// was rendered for. The headset then sees the frame from where the eye is now: parallax from head
// translation is corrected as well as rotation, at every display frame, whatever the stream's rate.
//
// A move uncovers what the frame never saw (behind a near object's edge). Two layers per eye: first a
// background layer, each vertex at the farthest depth around it and coloured from there, then the main
// layer at true depth without its triangles that straddle a depth edge (they would stretch the near
// object's edge across the gap). Uncovered pixels thus show the background beside them.

import * as THREE from 'three';

export const FAR = 50; // metres: where level 0 (no depth) goes, as far as the rotational quad
const EDGE_LEVELS = 3; // a 3x3 neighbourhood whose levels spread more than this (and 10%) holds an edge

const VERTEX = /* glsl */ `
uniform sampler2D map;
uniform vec2 texSize;    // the coded picture, pixels
uniform vec4 eye;        // first colour column, eye width, colour height, first strip column of this eye
uniform vec4 depthInfo;  // strip top row, near (m), levels, far (m)
uniform vec3 grid;       // samples across, samples down, colour pixels per sample
uniform vec4 frustum;    // the render projection's P00, P11, P02, P12
uniform float background;
attribute vec2 sampleAt; // this vertex's depth sample (column, row)
varying vec2 vUv;
varying float vNear;
varying float vFar;

vec2 clampSample(vec2 s) { return clamp(s, vec2(0.0), grid.xy - 1.0); }

float level(vec2 s) { // the sample's level: luma of its strip pixel (luma cancels chroma bled from above)
  vec2 px = vec2(eye.w + s.x + 0.5, depthInfo.x + s.y + 0.5);
  vec3 c = texture2D(map, vec2(px.x / texSize.x, 1.0 - px.y / texSize.y)).rgb;
  return floor(dot(c, vec3(0.299, 0.587, 0.114)) * depthInfo.z + 0.5);
}

vec2 sampleUv(vec2 s) { // where a sample was read in the eye's colour, 0..1 with y down
  return (min(s * grid.z + floor(grid.z / 2.0), eye.yz - 1.0) + 0.5) / eye.yz;
}

void main() {
  vec2 own = clampSample(sampleAt);
  float l = level(own), lo = l, hi = l;
  vec2 loAt = own;
  for (int dy = -1; dy <= 1; dy++) {
    for (int dx = -1; dx <= 1; dx++) {
      vec2 s = clampSample(own + vec2(float(dx), float(dy)));
      float v = level(s);
      if (v < lo) { lo = v; loAt = s; }
      hi = max(hi, v);
    }
  }
  bool edge = hi - lo > max(${EDGE_LEVELS}.0, 0.1 * hi);
  bool nearSide = l - lo > 0.5 * (hi - lo);
  vNear = edge && nearSide ? 1.0 : 0.0;
  vFar = edge && !nearSide ? 1.0 : 0.0;
  vec2 img = uv;
  vec2 colourAt = uv;
  if (background > 0.5 && edge) { l = lo; colourAt = sampleUv(loAt); }
  float d = l > 0.5 ? min(depthInfo.y * depthInfo.z / l, depthInfo.w) : depthInfo.w;
  vec2 ndc = vec2(2.0 * img.x - 1.0, 1.0 - 2.0 * img.y);
  vec3 p = vec3(d * (ndc.x + frustum.z) / frustum.x, d * (ndc.y + frustum.w) / frustum.y, -d);
  vUv = vec2((eye.x + colourAt.x * eye.y) / texSize.x, 1.0 - colourAt.y * eye.z / texSize.y);
  gl_Position = projectionMatrix * modelViewMatrix * vec4(p, 1.0);
}`;

const FRAGMENT = /* glsl */ `
uniform sampler2D map;
uniform float background;
varying vec2 vUv;
varying float vNear;
varying float vFar;
void main() {
  if (background < 0.5 && vNear > 0.01 && vFar > 0.01) discard; // straddles an edge: the layer below shows
  gl_FragColor = texture2D(map, vUv); // the decoded sRGB values as they are, as the rotational quad shows them
}`;

/** The stream's depth description, if it is one this client can use (else null: rotational reprojection). */
export function usableDepth(config) {
  const d = config?.depth;
  const int = (v, lo, hi) => Number.isInteger(v) && v >= lo && v <= hi;
  if (!d || typeof d !== 'object' || !Array.isArray(d.samples) || d.samples.length !== 2) return null;
  const eyeWidth = config.width / config.eyes;
  const ok = int(d.scale, 1, 64) && int(d.levels, 1, 255) && Number.isFinite(d.near) && d.near > 0 &&
    int(d.top, 1, config.height) && int(d.rows, 1, config.height - d.top) &&
    int(d.samples[0], 1, Math.ceil(eyeWidth / d.scale)) && int(d.samples[1], 1, Math.min(d.rows, d.top)) &&
    d.samples[0] * config.eyes <= config.width;
  return ok ? d : null;
}

/** Positions of the grid's vertices along one side of n colour pixels: the image's first edge, the pixel
 * centre of each depth sample, the far edge. Returns [uv 0..1, the sample each reads]. */
export function gridLine(n, count, scale) {
  const at = [[0, 0]];
  for (let i = 0; i < count; i++) at.push([(Math.min(i * scale + Math.floor(scale / 2), n - 1) + 0.5) / n, i]);
  at.push([1, count - 1]);
  return at;
}

export function gridGeometry(eyeWidth, height, depth) {
  const xs = gridLine(eyeWidth, depth.samples[0], depth.scale);
  const ys = gridLine(height, depth.samples[1], depth.scale);
  const uv = [];
  const sampleAt = [];
  for (const [v, j] of ys) {
    for (const [u, i] of xs) {
      uv.push(u, v);
      sampleAt.push(i, j);
    }
  }
  const index = [];
  const nx = xs.length;
  for (let r = 0; r + 1 < ys.length; r++) {
    for (let c = 0; c + 1 < nx; c++) {
      const a = r * nx + c;
      index.push(a, a + nx, a + 1, a + 1, a + nx, a + nx + 1);
    }
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute(new Float32Array(uv.length / 2 * 3), 3)); // in the shader
  g.setAttribute('uv', new THREE.Float32BufferAttribute(uv, 2));
  g.setAttribute('sampleAt', new THREE.Float32BufferAttribute(sampleAt, 2));
  g.setIndex(index);
  return g;
}

/** The two meshes (background, main) of eye `i` of a stream with depth, sharing one grid. */
export function depthMeshes(texture, config, depth, projection, i) {
  const eyeWidth = config.width / config.eyes;
  const geometry = gridGeometry(eyeWidth, depth.top, depth);
  const p = projection;
  return [1, 0].map((background) => {
    const material = new THREE.ShaderMaterial({
      vertexShader: VERTEX, fragmentShader: FRAGMENT, depthTest: true, depthWrite: true,
      depthFunc: THREE.LessEqualDepth,
      uniforms: {
        map: { value: texture }, texSize: { value: new THREE.Vector2(config.width, config.height) },
        eye: { value: new THREE.Vector4(i * eyeWidth, eyeWidth, depth.top, i * depth.samples[0]) },
        depthInfo: { value: new THREE.Vector4(depth.top, depth.near, depth.levels, FAR) },
        grid: { value: new THREE.Vector3(depth.samples[0], depth.samples[1], depth.scale) },
        frustum: { value: new THREE.Vector4(p[0], p[5], p[8], p[9]) }, background: { value: background },
      },
    });
    const mesh = new THREE.Mesh(geometry, material);
    mesh.renderOrder = background ? 0 : 1; // the background layer first: the main layer wins ties
    return mesh;
  });
}
