apiVersion: v2
name: instantxr
description: >-
  InstantXR on Kubernetes: an operator that turns a Scene (photos and glTF assets) into a trained NeRF scene,
  and an XRSession into a live WebXR stream of it (an encoder pod and N renderer pods).
type: application
version: 0.1.0
appVersion: "0.1.0"
kubeVersion: ">=1.30.0-0"
home: https://instantxr.dev
keywords: [nerf, webxr, streaming, operator]
