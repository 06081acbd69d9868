// The headset client: the session URL (/?token=...) opens this page. Data flows one way: the XR (or
// desktop) pose of each frame -> the session worker, which sends it up every 10 ms and decodes what comes
// back -> the display, which places each frame by the pose it was rendered for. window.instantxr exposes
// the state to tests and the benchmark.

import { addControllers } from './controllers.js';
import { Display } from './display.js';
import { Hud, Stats } from './hud.js';
import { floorHit, Locomotion, sticks } from './locomotion.js';
import { clock, DesktopControls } from './poses.js';
import * as protocol from './protocol.js';

const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get('token') ?? '';
const display = new Display($('view'));
const controls = new DesktopControls(display.camera, $('view'));
const hud = new Hud(display.scene);
const stats = new Stats();
const rig = new Locomotion();
const worker = new Worker(new URL('./session-worker.js', import.meta.url), { type: 'module' });
const grips = addControllers(display.renderer, display.scene);

const app = { stats, display, state: 'starting', error: null, config: null, renderers: null, firstFrame: false,
  posesSent: 0, keyRequests: 0, decoded: [],
  presenting: false, helloEyes: null, renderEyes: new Map(), rig, hud, teleports: 0, grips,
  freeze: (on) => worker.postMessage({ type: 'freeze', on }) };
window.instantxr = app;

const NOT_VALID = 'This session link is not valid (wrong or expired token).';
const FATAL = { 'bad-token': NOT_VALID, 'hello-first': NOT_VALID, 'session-ended': 'This session has ended.' };

function message(text, kind = 'info') {
  const el = $('message');
  el.textContent = text;
  el.className = text ? kind : '';
  hud.alert = kind === 'error' ? text : '';
}

worker.onmessage = ({ data }) => {
  const m = data.m;
  if (data.type === 'frame') {
    app.renderEyes.set(data.meta.poseSeq, data.eyes); // the last frames' render poses (tests read them)
    if (app.renderEyes.size > 256) app.renderEyes.delete(app.renderEyes.keys().next().value);
    app.decoded.push({ index: data.meta.index, key: data.meta.key }); // every decoded frame, shown or overtaken
    if (app.decoded.length > 64) app.decoded.shift();
    display.show(data.frame, data.eyes, data.meta, data.depth);
    if (!app.firstFrame) {
      app.firstFrame = true;
      waiting();
    }
  } else if (data.type === 'config') {
    app.config = m;
    display.configure(m);
    if (m.start && !controls.touched) controls.place(m.start.position, m.start.yaw, m.start.pitch);
    standAtStart();
    if (app.error) return; // a page that cannot show the stream keeps saying why
    waiting();
    // Asked here as well as in the worker, so the page can say so before any frame is due.
    VideoDecoder.isConfigSupported({ codec: m.codec, codedWidth: m.width, codedHeight: m.height })
      .then((s) => s.supported || unsupported(m.codec, `this browser cannot decode ${m.codec}`));
  } else if (data.type === 'timing') {
    stats.onTiming(m);
  } else if (data.type === 'error') {
    app.error = m;
    if (FATAL[m.code]) message(FATAL[m.code], 'error');
    else console.warn('instantxr: encoder says', m.code, m.message);
  } else if (data.type === 'renderers') {
    app.renderers = m;
    waiting();
  } else if (data.type === 'state') {
    app.state = data.name;
    if (data.name === 'connecting' || data.name === 'open') waiting();
    if (data.name === 'reconnecting') message(`Connection lost; reconnecting in ${(data.detail / 1000).toFixed(1)} s`);
    if (data.name === 'ended') message(FATAL['session-ended'], 'error');
    if (data.name === 'refused') message(NOT_VALID, 'error');
  } else if (data.type === 'unsupported') {
    unsupported(data.codec, data.reason);
  } else if (data.type === 'counters') {
    Object.assign(app, { posesSent: data.posesSent, keyRequests: data.keyRequests });
    stats.clientDrops = data.clientDrops;
  }
};

/** What the page says until the stream shows, and when every renderer has gone: never a blank page. */
function waiting() {
  if (app.error || ['reconnecting', 'ended', 'refused'].includes(app.state)) return;
  const r = app.renderers;
  const of = r?.expected ? ` of ${r.expected}` : '';
  let text = '';
  // A retry after a lost link says so: 'Connecting to the session…' between two retries read as a fresh start.
  if (app.state === 'connecting' && app.config) text = 'Connection lost; reconnecting…';
  else if (!app.config || app.state === 'connecting') text = 'Connecting to the session…';
  else if (r && r.joined === 0) {
    text = `Waiting for renderers: 0${of} joined. They are started when a viewer arrives; a cold start ` +
      'can take a minute.';
  } else if (!app.firstFrame) text = `Rendering the first frame (${r ? r.joined : 1}${of} renderers joined)…`;
  message(text);
}

function unsupported(codec, reason) {
  if (app.error) return; // the first reason is the one to fix (an insecure page has no decoder at all)
  app.error = { code: 'codec-unsupported', message: reason };
  message(`This browser cannot decode the stream (H.264, ${codec}): ${reason}. Use a current Chromium-based ` +
    'browser (Quest Browser, Chrome, Edge).', 'error');
}

/** The stream's views follow what is drawn: the desktop camera, or each XR eye. A change says hello again. */
function setHelloEyes(eyes) {
  if (JSON.stringify(eyes) === JSON.stringify(app.helloEyes)) return;
  const first = app.helloEyes === null;
  app.helloEyes = eyes;
  const hello = protocol.hello(token, eyes);
  if (first) {
    const scheme = location.protocol === 'https:' ? 'wss:' : 'ws:';
    worker.postMessage({ type: 'open', url: `${scheme}//${location.host}/session`, hello });
  } else {
    worker.postMessage({ type: 'hello', hello });
  }
}

// -- the frame loop ----------------------------------------------------------------------------------
let lastTime = 0;
let hudAt = 0;
display.renderer.setAnimationLoop((time, xrFrame) => {
  const posed = clock(); // the head pose below is this display frame's: what the picture is corrected for
  const dt = lastTime ? (time - lastTime) / 1000 : 0;
  lastTime = time;
  const xr = display.renderer.xr;
  let eyes = null;
  if (xrFrame) {
    const pose = xrFrame.getViewerPose(xr.getReferenceSpace());
    const cams = xr.getCamera().cameras;
    if (pose) {
      move(xrFrame, pose.transform.matrix, dt);
      app.sentHead = Array.from(pose.transform.matrix); // the head in the scene, as the eyes sent are
      eyes = pose.views.map((v) => Array.from(v.transform.matrix));
      if (cams.length === pose.views.length && cams.every((c) => c.viewport.z > 0 && c.viewport.w > 0)) {
        setHelloEyes(pose.views.map((v, i) => ({ projection: Array.from(v.projectionMatrix),
          viewport: [0, 0, cams[i].viewport.z, cams[i].viewport.w] })));
      }
    }
  } else {
    controls.update(dt);
    eyes = [Array.from(display.camera.matrixWorld.elements)];
    setHelloEyes([{ projection: Array.from(display.camera.projectionMatrix.elements),
      viewport: [0, 0, window.innerWidth, window.innerHeight] }]);
  }
  app.presenting = xr.isPresenting;
  if (eyes) {
    worker.postMessage({ type: 'pose', eyes, t: clock() });
    display.place(eyes, xr.isPresenting);
  }
  const shown = display.draw();
  if (display.showing && eyes) stats.onDrawn(clock() - posed);
  if (shown) stats.onShown(shown, clock());
  if (time - hudAt > 250) {
    hudAt = time;
    hud.update(stats.summary(), app.state, xr.isPresenting, app.sentHead);
  }
});

/** In VR the floor under the viewer's feet (local-floor's origin) is put at the scene's start spot, facing
 * its way: the headset stands where a photo was taken, not at the scene's origin (the room's is inside the
 * table). Every pose the page reads, and sends, is then the head's pose in the scene. */
function standAtStart() {
  const xr = display.renderer.xr;
  const start = app.config?.start;
  if (!xr.isPresenting || !start || !app.floorSpace || app.standing === start) return;
  rig.place(start.position[0], start.position[2], start.yaw);
  applyRig();
  app.standing = start;
}

/** The page's reference space: local-floor with its origin where the rig stands in the scene. */
function applyRig() {
  if (!app.floorSpace) return;
  const o = rig.offset();
  display.renderer.xr.setReferenceSpace(app.floorSpace.getOffsetReferenceSpace(
    new XRRigidTransform(o.position, o.orientation)));
}

/** One XR frame's locomotion: thumbsticks glide and snap-turn; the right trigger held aims a teleport at
 * the floor (a ring shows where), released it goes there. head: the viewer's 16-number matrix in the scene. */
function move(xrFrame, head, dt) {
  const fwd = [-head[8], -head[10]];
  const at = [head[12], head[14], Math.atan2(-fwd[0], -fwd[1])];
  const session = xrFrame.session;
  let moved = rig.update(sticks(session.inputSources), at, dt);
  const right = [...session.inputSources].find((src) => src.handedness === 'right');
  const pressed = right?.gamepad?.buttons?.[0]?.pressed ?? false;
  const ray = right && xrFrame.getPose(right.targetRaySpace, display.renderer.xr.getReferenceSpace());
  const m = ray?.transform.matrix;
  const hit = pressed && m ? floorHit([m[12], m[13], m[14]], [-m[8], -m[9], -m[10]]) : null;
  if (app.aiming && !pressed && app.target) { // released: go there
    rig.teleport(at, app.target[0], app.target[1]);
    app.teleports++;
    moved = true;
  }
  app.aiming = pressed;
  app.target = hit ?? (pressed ? app.target : null);
  display.marker(app.target);
  if (moved) applyRig();
}

// -- page controls -----------------------------------------------------------------------------------
window.addEventListener('resize', () => display.resize());
window.addEventListener('keydown', (e) => {
  if (e.code === 'KeyH') hud.toggle(display.renderer.xr.isPresenting, app.sentHead);
});

const enter = $('enter-vr');
async function setUpVR() {
  if (!navigator.xr || !(await navigator.xr.isSessionSupported('immersive-vr').catch(() => false))) {
    enter.textContent = 'VR not available: desktop mode (drag to look, WASD to walk, H for the HUD)';
    enter.disabled = true;
    setTimeout(() => enter.classList.add('faded'), 6000);
    return;
  }
  enter.textContent = 'Enter VR';
  enter.disabled = false;
  enter.onclick = async () => {
    if (display.renderer.xr.isPresenting) {
      display.renderer.xr.getSession().end();
      return;
    }
    let session;
    try {
      session = await navigator.xr.requestSession('immersive-vr', { requiredFeatures: ['local-floor'] });
    } catch (e) { // refused permission, no floor-level tracking, another session running
      message(`VR could not start: ${e.name}: ${e.message}`, 'error');
      return;
    }
    session.addEventListener('squeeze', () => hud.toggle(true, app.sentHead));
    session.addEventListener('inputsourceschange', () => (app.aiming = false));
    session.addEventListener('end', () => {
      enter.textContent = 'Enter VR';
    });
    await display.renderer.xr.setSession(session);
    app.floorSpace = display.renderer.xr.getReferenceSpace();
    rig.place(0, 0, 0); // a new session starts where local-floor is, until the start spot says otherwise
    app.floorSpace.addEventListener?.('reset', () => { // recentred, or tracking lost and found: the rig stays
      app.resets = (app.resets ?? 0) + 1;
      applyRig();
    });
    app.standing = null;
    standAtStart();
    enter.textContent = 'Exit VR';
  };
}
setUpVR();
if (!window.isSecureContext) { // browsers give WebCodecs and WebXR to secure pages only
  app.error = { code: 'insecure-context', message: location.origin };
  message(`This page must be opened over https, or as localhost on this machine: browsers decode video and run ` +
    `VR only on secure pages, and ${location.origin} is not one.`, 'error');
} else if (!('VideoDecoder' in window)) {
  app.error = { code: 'codec-unsupported', message: 'no WebCodecs' };
  message('This browser has no WebCodecs VideoDecoder; use a current Chromium (Quest Browser, Chrome, Edge).',
    'error');
}
if (!token) message('No session token in the address: open the link the session printed.', 'error');
