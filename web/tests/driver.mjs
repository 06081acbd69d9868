// Drives the web client in Debian's Chromium (headless, playwright-core, never a downloaded browser),
// optionally with IWER emulating a Quest 3, and writes what it saw to OUT/result.json plus screenshots.
// The assertions live with the servers they need, in tests/test_web_client.py and the e2e benchmark.
//
//   node web/tests/driver.mjs --url URL --scenario NAME --out DIR [--seconds S] [--frames N] [--no-hud]
//                             [--trust-spki BASE64]
//
// Scenarios: desktop, still (desktop, no input), xr, reproject, lifecycle (prints each phase on stdout for
// the test that stops and restarts the encoder), waiting (for the test that starts a renderer late), refused (waits for a final error), nocodec (a browser
// whose decoder refuses H.264), insecure (a plain-http page that is not localhost), bench (VR with the head turning, motion-to-photon records).

import { mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { basename, join } from 'node:path';
import { parseArgs } from 'node:util';
import { chromium } from 'playwright-core';

const { values: args } = parseArgs({ options: {
  url: { type: 'string' }, scenario: { type: 'string', default: 'desktop' }, out: { type: 'string', default: '.' },
  seconds: { type: 'string', default: '10' }, width: { type: 'string', default: '640' },
  height: { type: 'string', default: '360' }, frames: { type: 'string', default: '8' },
  'no-hud': { type: 'boolean', default: false },
  'trust-spki': { type: 'string' }, // base64 SHA-256 of a certificate's public key to accept (up --lan's own)
} });
const phase = (name) => console.log(`phase: ${name}`);
const T0 = Date.now();
// Each wait's cost, as it ends: a driver killed for running long still says where its time went.
const step = (what, since) => console.log(`step: ${what} in ${Date.now() - since} ms (${Date.now() - T0} ms in)`);
const require = createRequire(import.meta.url);
const IWER = readFileSync(require.resolve('iwer/build/iwer.min.js'), 'utf8');
const IPD = 0.063;

// Chromium as this machine runs it: no sandbox (root), no GPU (SwiftShader WebGL), no background traffic
// (the network is closed; Chromium's own connections would be refused, many at a time).
const FLAGS = ['--no-sandbox', '--disable-gpu', '--enable-unsafe-swiftshader', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--autoplay-policy=no-user-gesture-required'];

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function screenshot(page, path) {
  const t = Date.now();
  await page.screenshot({ path });
  step(`capture ${basename(path)}`, t);
}

async function until(page, predicate, arg, timeoutMs, what) {
  const t = Date.now();
  try {
    await page.waitForFunction(predicate, arg, { timeout: timeoutMs, polling: 50 });
    step(what, t);
  } catch (e) {
    const s = await page.evaluate(() => ({ state: window.instantxr?.state, error: window.instantxr?.error,
      shown: window.instantxr?.stats.shown, message: document.getElementById('message')?.textContent }));
    throw new Error(`timed out waiting for ${what}: ${JSON.stringify(s)}`);
  }
}

const snapshot = (page) => page.evaluate(() => {
  const a = window.instantxr;
  const last = a.stats.records.at(-1);
  return { state: a.state, error: a.error, config: a.config, renderers: a.renderers, presenting: a.presenting,
    posesSent: a.posesSent,
    keyRequests: a.keyRequests, summary: a.stats.summary(), records: a.stats.records,
    lastShown: last ? { ...last, eyes: a.renderEyes.get(last.poseSeq) ?? null } : null,
    camera: Array.from(a.display.camera.matrixWorld.elements),
    projection: Array.from(a.display.camera.projectionMatrix.elements),
    message: document.getElementById('message').textContent, hud: a.display && document.getElementById('hud') ?
      getComputedStyle(document.getElementById('hud')).display : null };
});

async function enterVR(page) {
  await until(page, () => !document.getElementById('enter-vr').disabled, null, 10000, 'the Enter VR button');
  await page.click('#enter-vr');
  await until(page, () => window.instantxr.presenting, null, 10000, 'the immersive session');
}

/** Turn the emulated head by `deg` about the vertical (positive: to the left), from where it looks now. */
const turnHead = (page, deg) => page.evaluate((d) => {
  const q = window.__xrDevice.quaternion;
  const h = (d * Math.PI) / 360;
  const [x, y, z, w] = [q.x, q.y, q.z, q.w];
  const [s, c] = [Math.sin(h), Math.cos(h)]; // (0, s, 0, c) * q: a turn about the world's vertical
  window.__xrDevice.quaternion.set(c * x + s * z, c * y + s * w, c * z - s * x, c * w - s * y);
}, deg);

const frames = (page, n) => page.evaluate((k) => new Promise((resolve) => {
  const s = window.instantxr.display.renderer.xr.getSession?.();
  const raf = s ? (f) => s.requestAnimationFrame(f) : requestAnimationFrame;
  let left = k;
  const tick = () => (--left <= 0 ? resolve() : raf(tick));
  raf(tick);
}), n);

/** A screenshot of the picture as it stands: the stream frozen first (its last frame stays up). On a loaded
 * 2-core machine, Chromium 156 could leave a capture of a streaming immersive page unanswered for 30 s (CI,
 * 2026-12-25); frozen, the same captures take 1-3 s. */
async function stillShot(page, path) {
  await page.evaluate(() => window.instantxr.freeze(true));
  await sleep(200); // frames already decoding still land
  await frames(page, 3);
  await screenshot(page, path);
}

const shownAtLeast = (page, n, what, ms = 30000) =>
  until(page, (k) => window.instantxr.stats.shown >= k, n, ms, what);
const shownCount = (page) => page.evaluate(() => window.instantxr.stats.shown);

/** n frames shown since the stream turned stereo: desktop frames shown before entering VR do not count (a
 * frozen picture taken before the first stereo frame reached the new quads was blank: a flaky reproject test). */
async function stereoFrames(page, n, timeoutMs) {
  const base = await shownCount(page);
  await until(page, (want) => window.instantxr.stats.shown >= want, base + n, timeoutMs, 'frames in VR');
}

const scenarios = {
  async still(page, out) {
    await shownAtLeast(page, +args.frames, 'frames', +args.seconds * 1000);
    await sleep(300);
    await screenshot(page, join(out, 'still.png'));
    return snapshot(page);
  },

  async waiting(page, out) { // the encoder starts with no renderer; the test starts one after 'phase: waiting'
    await until(page, () => window.instantxr.renderers?.joined === 0, null, 30000, 'the renderers count');
    const waitingMessage = await page.textContent('#message');
    await screenshot(page, join(out, 'waiting.png'));
    phase('waiting');
    await shownAtLeast(page, 3, 'frames once a renderer joined', 60000);
    return { waitingMessage, streamingMessage: await page.textContent('#message'), ...(await snapshot(page)) };
  },

  async lifecycle(page, out) {
    await shownAtLeast(page, 3, 'frames');
    phase('streaming');
    await until(page, () => window.instantxr.state === 'reconnecting', null, 30000, 'the client to notice');
    const message = await page.textContent('#message');
    await screenshot(page, join(out, 'reconnecting.png'));
    phase('reconnecting');
    await shownAtLeast(page, (await shownCount(page)) + 3, 'frames after reconnecting', 60000);
    phase('resumed');
    await until(page, () => window.instantxr.state === 'ended', null, 30000, 'the session to end');
    await screenshot(page, join(out, 'ended.png'));
    return { reconnectingMessage: message, ...(await snapshot(page)) };
  },

  async insecure(page, out) { // a plain-http page that is not localhost: it must say why it shows nothing
    await until(page, () => window.instantxr.error?.code === 'insecure-context', null, 15000, 'the page to say so');
    await screenshot(page, join(out, 'insecure.png'));
    return snapshot(page);
  },

  async refused(page, out) {
    await until(page, () => ['refused', 'ended'].includes(window.instantxr.state), null, 15000, 'a final error');
    await sleep(1500); // long enough for a reconnect attempt, which must not happen
    await screenshot(page, join(out, 'refused.png'));
    return snapshot(page);
  },

  async nocodec(page, out) {
    await until(page, () => window.instantxr.error?.code === 'codec-unsupported', null, 15000, 'the codec error');
    await screenshot(page, join(out, 'nocodec.png'));
    return snapshot(page);
  },

  /** Skip packets for a while (as a stalled tab would): the client must ask for a key frame and resume on it. */
  async gap(page, out) {
    await shownAtLeast(page, +args.frames, 'frames');
    await page.evaluate(() => window.instantxr.freeze(true));
    await sleep(500);
    const before = await snapshot(page);
    const last = await page.evaluate(() => Math.max(...window.instantxr.decoded.map((d) => d.index)));
    await page.evaluate(() => window.instantxr.freeze(false));
    await shownAtLeast(page, before.summary.shown + 5, 'frames after the gap');
    const after = await snapshot(page);
    const decoded = await page.evaluate((i) => window.instantxr.decoded.filter((d) => d.index > i), last);
    return { keyRequestsBefore: before.keyRequests, resumed: after.records.filter((r) => r.index > last), decoded,
      ...after };
  },

  async desktop(page, out) {
    await until(page, (n) => window.instantxr.stats.shown >= n, +args.frames, 30000, 'frames on the desktop');
    await page.keyboard.down('KeyW'); // walk forward a little: the pose must follow
    await sleep(300);
    await page.keyboard.up('KeyW');
    const before = await snapshot(page);
    const n = before.summary.shown;
    await until(page, (k) => window.instantxr.stats.shown >= k + 3, n, 30000, 'frames after walking');
    await screenshot(page, join(out, 'desktop.png'));
    const shown = await snapshot(page);
    await page.keyboard.press('KeyH');
    await sleep(400); // the HUD redraws at 4 Hz
    const hudAfterToggle = await page.evaluate(() => getComputedStyle(document.getElementById('hud')).display);
    return { walked: before.camera, hudAfterToggle, ...shown };
  },

  async xr(page, out) {
    await enterVR(page);
    await until(page, () => window.instantxr.config?.eyes === 2, null, 15000, 'a stereo stream');
    await stereoFrames(page, +args.frames, 30000);
    await page.evaluate(() => window.__xrDevice.position.set(0.3, 1.6, -0.2)); // step and turn: poses follow
    await turnHead(page, 20);
    const n = (await snapshot(page)).summary.shown;
    await until(page, (k) => window.instantxr.stats.shown >= k + 4, n, 30000, 'frames after moving');
    await stillShot(page, join(out, 'xr.png'));
    const s = await snapshot(page);
    return { ...s, ipd: IPD };
  },

  /** Thumbsticks and a teleport (IWER's Quest 3 controllers): where the head is in the scene after each. */
  async locomotion(page, out) {
    await enterVR(page);
    await until(page, () => window.instantxr.config?.eyes === 2, null, 15000, 'a stereo stream');
    await stereoFrames(page, 3, 30000);
    const head = () => page.evaluate(() => {
      const a = window.instantxr;
      return { head: a.sentHead, rig: { x: a.rig.x, z: a.rig.z, yaw: a.rig.yaw }, teleports: a.teleports,
        ring: a.display.ring.visible ? a.display.ring.position.toArray() : null };
    });
    const stick = (hand, x, y) => page.evaluate(([h, sx, sy]) => window.__xrDevice.controllers[h]
      .updateAxes('thumbstick', sx, sy), [hand, x, y]);
    const start = await head();
    await until(page, () => window.instantxr.grips.every((g) => { // each hand's model, from this origin
      let meshes = 0;
      g.traverse((o) => { meshes += o.isMesh ? 1 : 0; });
      return meshes > 0;
    }), null, 30000, 'the controller models');
    const models = await page.evaluate(() => window.instantxr.grips.map((g) => ({
      profile: g.children[0]?.motionController?.id ?? null, visible: g.visible })));
    const held = await page.evaluate(() => performance.now());
    await stick('left', 0, -1); // pushed away: forward, for a second
    await sleep(1000);
    await stick('left', 0, 0);
    const heldMs = (await page.evaluate(() => performance.now())) - held;
    await frames(page, 3);
    const glided = { ...(await head()), heldMs, glidedS: await page.evaluate(() => window.instantxr.rig.glided),
      speed: await page.evaluate(() => window.instantxr.rig.speed) };
    await page.evaluate(() => window.__xrDevice.position.set(0.4, 1.6, 0.3)); // a step aside in the room
    await frames(page, 3);
    const stepped = await head();
    await stick('right', 1, 0); // flicked right: one snap, however long it is held
    await frames(page, 10);
    await stick('right', 0, 0);
    await frames(page, 3);
    const turned = await head();
    await page.evaluate(() => { // the right controller held at the hip, pointing ahead and down
      const c = window.__xrDevice.controllers.right;
      c.position.set(0.2, 1.0, -0.3);
      c.quaternion.set(-0.3826834, 0, 0, 0.9238795); // 45 degrees down
      c.updateButtonValue('trigger', 1);
    });
    await frames(page, 5);
    const aiming = await head();
    await page.evaluate(() => window.__xrDevice.controllers.right.updateButtonValue('trigger', 0));
    await frames(page, 5);
    const teleported = await head();
    const hud = () => page.evaluate(() => ({ visible: window.instantxr.hud.plane.visible,
      at: window.instantxr.hud.plane.position.toArray(), head: window.instantxr.sentHead }));
    const hudOff = await hud();
    const squeeze = (v) => page.evaluate((x) => window.__xrDevice.controllers.left.updateButtonValue('squeeze', x), v);
    await squeeze(1);
    await frames(page, 3);
    await squeeze(0);
    await frames(page, 3);
    await sleep(400); // the HUD redraws at 4 Hz
    const hudShown = await hud();
    await stick('left', 0, -1);
    await frames(page, 20);
    await stick('left', 0, 0);
    await frames(page, 3);
    await sleep(400);
    const hudLeftBehind = await hud();
    return { start, glided, stepped, turned, aiming, teleported, hudOff, hudShown, hudLeftBehind, models,
      ...(await snapshot(page)) };
  },

  /** Freeze the picture, step 10 cm to the left and turn 10 degrees left: the frozen frame, reprojected
   * with its depth and then by rotation only, against a fresh frame rendered from where the head is now. */
  async reproject(page, out) {
    await enterVR(page);
    await until(page, () => window.instantxr.config?.eyes === 2, null, 15000, 'a stereo stream');
    await stereoFrames(page, +args.frames, 30000);
    await stillShot(page, join(out, 'before.png'));
    await page.evaluate(() => { window.__xrDevice.position.x -= 0.1; });
    await turnHead(page, 10);
    await frames(page, 3);
    await screenshot(page, join(out, 'depth.png'));
    await page.evaluate(() => { window.instantxr.display.reprojection = 'rotation'; });
    await frames(page, 3);
    await screenshot(page, join(out, 'rotation.png'));
    await page.evaluate(() => { window.instantxr.display.reprojection = 'depth'; });
    await page.evaluate(() => window.instantxr.freeze(false));
    await stereoFrames(page, 8, 30000);
    await stillShot(page, join(out, 'fresh.png'));
    const s = await snapshot(page);
    const views = await page.evaluate(() => window.instantxr.display.renderer.xr.getCamera().cameras.map((c) => ({
      projection: Array.from(c.projectionMatrix.elements), viewport: c.viewport.toArray() })));
    return { ...s, turnedDeg: 10, steppedM: 0.1, views, grids: await page.evaluate(() => window.instantxr.display.grids.length) };
  },

  /** Motion-to-photon records for the benchmark: keep the head moving for --seconds. */
  async bench(page, out) {
    await enterVR(page);
    await until(page, () => window.instantxr.config?.eyes === 2, null, 15000, 'a stereo stream');
    await stereoFrames(page, 3, 60000);
    await page.evaluate(() => { window.instantxr.stats.records.length = 0; window.instantxr.stats.keep = 1e6; });
    const t0 = Date.now();
    while (Date.now() - t0 < +args.seconds * 1000) {
      await turnHead(page, 1);
      await sleep(50);
    }
    await screenshot(page, join(out, 'bench.png'));
    return snapshot(page);
  },
};

const out = args.out;
mkdirSync(out, { recursive: true });
// As a person does on a headset's certificate warning: this one certificate accepted, no other.
const trust = args['trust-spki'] ? [`--ignore-certificate-errors-spki-list=${args['trust-spki']}`] : [];
const launched = Date.now();
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: [...FLAGS, ...trust] });
step('browser launch', launched);
const console_ = [];
const requests = []; // every URL the page asked for: all must be the page's own origin
let result;
try {
  const page = await browser.newPage({ viewport: { width: +args.width, height: +args.height } });
  page.on('console', (m) => console_.push(`${m.type()}: ${m.text()}`));
  page.on('request', (r) => requests.push(r.url()));
  page.on('pageerror', (e) => console_.push(`pageerror: ${e.message}`));
  if (args.scenario === 'nocodec') { // as a Chromium built without H.264 answers
    await page.addInitScript(() => {
      VideoDecoder.isConfigSupported = async (config) => ({ supported: false, config });
    });
  }
  if (['xr', 'reproject', 'bench', 'locomotion'].includes(args.scenario)) {
    await page.addInitScript(`${IWER}
      const device = new IWER.XRDevice(IWER.metaQuest3);
      device.ipd = ${IPD};
      device.stereoEnabled = true; // IWER draws one view by default; a headset has two
      device.installRuntime({ forceInstall: true }); // headless Chromium has a navigator.xr without VR
      // IWER 2.5.0 copies getOffsetReferenceSpace's XRRigidTransform as if it were a matrix (its offset comes
      // out NaN); the WebXR spec passes a transform, as the page does. Hand IWER the transform's matrix.
      const offset = IWER.XRReferenceSpace.prototype.getOffsetReferenceSpace;
      IWER.XRReferenceSpace.prototype.getOffsetReferenceSpace = function (t) { return offset.call(this, t.matrix); };
      window.__xrDevice = device;`);
  }
  const loading = Date.now();
  await page.goto(args.url);
  step('page load', loading);
  if (args['no-hud']) await page.keyboard.press('KeyH');
  result = { ok: true, ...(await scenarios[args.scenario](page, out)) };
} catch (e) {
  result = { ok: false, failure: String(e.stack ?? e) };
} finally {
  result.console = console_;
  result.requests = requests;
  writeFileSync(join(out, 'result.json'), JSON.stringify(result, null, 1));
  await browser.close();
}
console.log(JSON.stringify({ ok: result.ok, failure: result.failure, shown: result.summary?.shown }));
process.exit(result.ok ? 0 : 1);
