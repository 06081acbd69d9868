// Depth reprojection, as CloudXR.js does it: each eye's frame is a grid mesh with a vertex per depth sample
// (encoder/depth.py's strip under the colour), pushed out to that depth and placed by the pose the frame
// was rendered for. The headset then sees the frame from where the eye is now: parallax from head
// translation is corrected as well as rotation, at every display frame, whatever the stream's rate.
//
// A move uncovers what the frame never saw (behind a near object's edge). Two layers per eye: first a
// background layer, each vertex at the farthest depth RADIUS samples around and of the colour there (it is
// behind the main layer, hidden, except where that one moved away or tore); then the main layer at true
// depth, torn where depth breaks and the move opens the break: an edge's vertex (depthgrid.js) whose
// neighbours the move pulls apart on screen marks its triangles, and a triangle all of whose corners are
// marked is dropped. What the move uncovers thus shows the background beside it instead of the near
// object's edge stretched over it, and a still head sees the frame exactly as it came. The per-sample work
// is done once per frame in the session worker; the shader only places vertices for the head's pose.

import * as THREE from 'three';
import { usableDepth } from './depthgrid.js';

export { usableDepth };
export const FAR = 50; // metres: where level 0 (no depth) goes, as far as the rotational quad
const STRETCH = 1.5; // an edge vertex's neighbours this much farther apart on screen than in the frame: torn

const VERTEX = /* glsl */ `
uniform sampler2D map;
uniform vec2 texSize;    // the coded picture, pixels
uniform vec3 eye;        // first colour column, eye width, colour height
uniform vec3 depthInfo;  // near (m), levels, far (m)
uniform vec3 grid;       // samples across, samples down, colour pixels per sample
uniform vec4 frustum;    // the render projection's P00, P11, P02, P12
uniform float background;
attribute vec2 sampleAt; // this vertex's depth sample (column, row)
attribute vec3 depthAt;  // its level, the farthest level around it, 1 if it is an edge's
attribute vec4 around;   // the levels left, right, above and below it
attribute vec2 farUv;    // where that farthest level's colour is (0..1, y down)
varying vec3 vUvZ;       // the colour's uv times the render camera's depth, and that depth (see main)
varying vec3 vColour;    // the background layer's: one colour a vertex (a uv between two far sides would cross the near object)
varying float vTear;

vec2 sampleUv(vec2 s) { // where a sample was read in the eye's colour, 0..1 with y down
  s = clamp(s, vec2(0.0), grid.xy - 1.0);
  return (min(s * grid.z + floor(grid.z / 2.0), eye.yz - 1.0) + 0.5) / eye.yz;
}

vec2 ndcOf(vec2 uv) { return vec2(2.0 * uv.x - 1.0, 1.0 - 2.0 * uv.y); }

vec3 pointAt(vec2 ndc, float l) { // the render camera's point at that NDC and level
  float d = l > 0.5 ? min(depthInfo.x * depthInfo.y / l, depthInfo.z) : depthInfo.z;
  return vec3(d * (ndc.x + frustum.z) / frustum.x, d * (ndc.y + frustum.w) / frustum.y, -d);
}

vec2 onScreen(vec3 p) {
  vec4 c = projectionMatrix * modelViewMatrix * vec4(p, 1.0);
  return c.xy / max(c.w, 1e-6);
}

float stretch(vec2 s, float l, vec2 from, vec2 fromNow) { // how much farther a neighbour is on screen now
  vec2 ndc = ndcOf(sampleUv(s));
  return length(onScreen(pointAt(ndc, l)) - fromNow) / max(length(ndc - from), 1e-6);
}

void main() {
  float l = background > 0.5 ? depthAt.y : depthAt.x;
  vTear = 0.0;
  if (background < 0.5 && depthAt.z > 0.5) { // an edge's vertex: does the move pull its neighbours apart?
    vec2 me = ndcOf(sampleUv(sampleAt));
    vec2 meNow = onScreen(pointAt(me, l));
    float most = max(max(stretch(sampleAt - vec2(1.0, 0.0), around.x, me, meNow),
                         stretch(sampleAt + vec2(1.0, 0.0), around.y, me, meNow)),
                     max(stretch(sampleAt - vec2(0.0, 1.0), around.z, me, meNow),
                         stretch(sampleAt + vec2(0.0, 1.0), around.w, me, meNow)));
    vTear = most > float(${STRETCH}) ? 1.0 : 0.0;
  }
  vec2 colourAt = background > 0.5 ? farUv : uv;
  vec2 texUv = vec2((eye.x + colourAt.x * eye.y) / texSize.x, 1.0 - colourAt.y * eye.z / texSize.y);
  vColour = background > 0.5 ? texture2D(map, texUv).rgb : vec3(0.0);
  vec3 p = pointAt(ndcOf(uv), l);
  // The colour must be read as the frame's own pixels are laid out, affine in the frame's image: uv x depth
  // and depth are linear in space, so interpolated in 3D (as every varying is) their ratio is exactly that.
  // uv itself, interpolated in 3D, would bend the picture inside triangles that are steep in depth.
  vUvZ = vec3(texUv * -p.z, -p.z);
  gl_Position = projectionMatrix * modelViewMatrix * vec4(p, 1.0);
}`;

const FRAGMENT = /* glsl */ `
uniform sampler2D map;
uniform float background;
varying vec3 vUvZ;
varying vec3 vColour;
varying float vTear;
void main() {
  if (background > 0.5) {
    gl_FragColor = vec4(vColour, 1.0);
    return;
  }
  if (vTear > 0.999) discard; // torn: the background layer shows through
  gl_FragColor = texture2D(map, vUvZ.xy / vUvZ.z); // the decoded sRGB values as they are, as the quad shows them
}`;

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
  const n = uv.length / 2;
  g.setAttribute('position', new THREE.Float32BufferAttribute(new Float32Array(n * 3), 3)); // in the shader
  g.setAttribute('uv', new THREE.Float32BufferAttribute(uv, 2));
  g.setAttribute('sampleAt', new THREE.Float32BufferAttribute(sampleAt, 2));
  for (const [name, size] of [['depthAt', 3], ['around', 4], ['farUv', 2]]) {
    g.setAttribute(name, new THREE.Float32BufferAttribute(new Float32Array(n * size), size));
  }
  g.setIndex(index);
  return g;
}

/** A new frame's analysis of one eye (depthgrid.js analyse) into its grid's per-vertex attributes. */
export function fillGrid(g, a, depth, eyeWidth) {
  const [nx, ny] = depth.samples;
  const s = g.getAttribute('sampleAt').array;
  const [d, r, f] = ['depthAt', 'around', 'farUv'].map((k) => g.getAttribute(k));
  const at = (i, j) => a.levels[Math.min(Math.max(j, 0), ny - 1) * nx + Math.min(Math.max(i, 0), nx - 1)];
  const centre = (n, i) => (Math.min(i * depth.scale + Math.floor(depth.scale / 2), n - 1) + 0.5) / n;
  for (let v = 0; v < s.length / 2; v++) {
    const i = s[2 * v];
    const j = s[2 * v + 1];
    const k = j * nx + i;
    d.array.set([a.levels[k], a.far[k], a.edge[k]], 3 * v);
    r.array.set([at(i - 1, j), at(i + 1, j), at(i, j - 1), at(i, j + 1)], 4 * v);
    const far = a.farAt[k];
    f.array.set([centre(eyeWidth, far % nx), centre(depth.top, Math.floor(far / nx))], 2 * v);
  }
  for (const x of [d, r, f]) x.needsUpdate = true;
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
        eye: { value: new THREE.Vector3(i * eyeWidth, eyeWidth, depth.top) },
        depthInfo: { value: new THREE.Vector3(depth.near, depth.levels, FAR) },
        grid: { value: new THREE.Vector3(depth.samples[0], depth.samples[1], depth.scale) },
        frustum: { value: new THREE.Vector4(p[0], p[5], p[8], p[9]) }, background: { value: background },
      },
    });
    const mesh = new THREE.Mesh(geometry, material);
    mesh.renderOrder = background ? 0 : 1; // the background layer first: the main layer wins ties
    return mesh;
  });
}
