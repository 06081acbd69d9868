// The controllers, drawn where they are: three's XRControllerModelFactory with the WebXR input profiles'
// models served by this page's own origin (web/node_modules/@webxr-input-profiles/assets, pinned), never
// the CDN the factory defaults to. A headset whose profile is not among those served gets no model, and
// says so on the console; locomotion does not need one.

import * as THREE from 'three';
import { XRControllerModelFactory } from 'three/addons/webxr/XRControllerModelFactory.js';

export const PROFILES = new URL('../node_modules/@webxr-input-profiles/assets/dist/profiles', import.meta.url).href;

/** The models' physically based materials as unlit ones (their textures and colours kept): a controller needs
 * no lighting, and a headset's GPU has better to do (a software one, headless Chromium's, fell below 10 fps
 * drawing them lit, PBR or Lambert). */
function unlit(model) {
  model.traverse((o) => {
    if (!o.isMesh) return;
    const m = o.material;
    o.material = new THREE.MeshBasicMaterial({ color: m.color, map: m.map, transparent: m.transparent,
      opacity: m.opacity });
    m.dispose();
  });
}

/** A grip per hand, each with its model once the input source says which it is. Returns the grips. */
export function addControllers(renderer, scene) {
  const factory = new XRControllerModelFactory(null, unlit);
  factory.setPath(PROFILES);
  return [0, 1].map((i) => {
    const grip = renderer.xr.getControllerGrip(i);
    grip.add(factory.createControllerModel(grip));
    scene.add(grip);
    return grip;
  });
}
