# The encoder: the session server (client and renderer WebSockets, scheduling, H.264) and the web client's
# static files. No torch. Non-root, read-only root filesystem friendly (writes only to $HOME=/tmp).
#   buildah bud -f images/encoder/Dockerfile --build-arg BASE=... -t instantxr/encoder:dev .
ARG BASE=docker.io/library/debian:bookworm-slim
FROM ${BASE}
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*
RUN python3 -m venv /opt/instantxr
COPY images/encoder/requirements.txt /tmp/requirements.txt
RUN --mount=type=cache,target=/root/.cache/pip /opt/instantxr/bin/pip install -q -r /tmp/requirements.txt
# The encoder package alone (its own program: it never imports the renderer), and its launcher.
COPY encoder /opt/instantxr/lib/python3.11/site-packages/instantxr/encoder
COPY images/encoder/instantxr-encoder /opt/instantxr/bin/
COPY web/index.html /opt/instantxr/web/
COPY web/src /opt/instantxr/web/src
COPY web/node_modules/three/build/three.module.js web/node_modules/three/build/three.core.js \
     /opt/instantxr/web/node_modules/three/build/
# The controller models (web/src/controllers.js): three's factory and loader, and the input profiles of
# Meta's controllers plus the factory's default; the profile list is cut to what is here, so a headset
# with another profile falls back to the default instead of asking for a file that is not.
COPY web/node_modules/three/examples/jsm/webxr/XRControllerModelFactory.js /opt/instantxr/web/node_modules/three/examples/jsm/webxr/
COPY web/node_modules/three/examples/jsm/loaders/GLTFLoader.js /opt/instantxr/web/node_modules/three/examples/jsm/loaders/
COPY web/node_modules/three/examples/jsm/libs/motion-controllers.module.js /opt/instantxr/web/node_modules/three/examples/jsm/libs/
COPY web/node_modules/three/examples/jsm/utils/BufferGeometryUtils.js web/node_modules/three/examples/jsm/utils/SkeletonUtils.js \
     /opt/instantxr/web/node_modules/three/examples/jsm/utils/
ARG PROFILES=web/node_modules/@webxr-input-profiles/assets/dist/profiles
COPY ${PROFILES}/profilesList.json /opt/instantxr/web/${PROFILES}/
COPY ${PROFILES}/meta-quest-touch-plus /opt/instantxr/web/${PROFILES}/meta-quest-touch-plus
COPY ${PROFILES}/meta-quest-touch-pro /opt/instantxr/web/${PROFILES}/meta-quest-touch-pro
COPY ${PROFILES}/oculus-touch-v3 /opt/instantxr/web/${PROFILES}/oculus-touch-v3
COPY ${PROFILES}/generic-trigger /opt/instantxr/web/${PROFILES}/generic-trigger
RUN python3 -c "import json, os, sys; d = sys.argv[1]; f = os.path.join(d, 'profilesList.json'); \
    l = json.load(open(f)); json.dump({k: v for k, v in l.items() \
    if os.path.isdir(os.path.join(d, os.path.dirname(v['path'])))}, open(f, 'w'))" /opt/instantxr/web/${PROFILES}
ENV PATH=/opt/instantxr/bin:$PATH INSTANTXR_WEB=/opt/instantxr/web HOME=/tmp PYTHONDONTWRITEBYTECODE=1
USER 1000:1000
EXPOSE 8080
ENTRYPOINT ["instantxr-encoder"]
CMD ["--help"]
