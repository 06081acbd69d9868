"""The product end to end on the test cluster (`make e2e`), as a cluster operator and a user would run it:

helm install -> a Scene of the built-in example room (photos as an archive over HTTP, poses left out so COLMAP
runs) -> its Jobs in real pods -> Ready with metrics -> an XRSession -> renderer and encoder pods Ready -> a
headset stand-in opens the session URL with its token, sends poses and gets H.264 frames, which must show what
the trained scene renders from that pose -> Chromium opens the same URL (the real web client) -> everything
deleted, and nothing may be left.

Each stage's time is printed and saved to $E2E_OUT (default test-out/e2e)/e2e.json. Needs root, the images
(`make images`) and the cluster's binaries (`make deps-k8s`); brings the cluster up if it is not.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cluster  # noqa: E402
from cluster import DIR, NODE_IP, in_ns  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(os.environ.get("E2E_OUT", ROOT / "test-out" / "e2e"))
HELM = os.environ.get("HELM", str(Path.home() / ".cache/instantxr/bin/helm-v4.3.2"))
NS, SYSTEM, RELEASE = "e2e", "instantxr-system", "instantxr"
PHOTO_PORT = 8099
EYE = (160, 120)  # per eye, the example's 320x240 halved
TRAIN_STEPS = 1000  # a step budget, not seconds: the same scene however busy the machine is
times: dict[str, float] = {}


class Failed(SystemExit):
    pass


def kubectl(*args: str, check: bool = True, input: str | None = None) -> str:
    r = cluster.kubectl(*args, check=False, input=input)
    if check and r.returncode != 0:
        raise Failed(f"e2e: kubectl {' '.join(args)} failed: {r.stderr.strip()}")
    return r.stdout


def get(kind: str, name: str, ns: str = NS) -> dict | None:
    r = cluster.kubectl("-n", ns, "get", kind, name, "-o", "json", check=False)
    return json.loads(r.stdout) if r.returncode == 0 else None


def wait_for(what: str, ok, timeout: float, every: float = 1.0, why=lambda: ""):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = ok()
        if v:
            return v
        time.sleep(every)
    raise Failed(f"e2e: {what}: not after {timeout:.0f} s. {why()}")


@contextlib.contextmanager
def stage(name: str):
    """Times a block into `times`, printing as it starts and ends."""
    t0 = time.monotonic()
    print(f"e2e: {name} ...", file=sys.stderr, flush=True)
    yield
    times[name] = round(time.monotonic() - t0, 1)
    print(f"e2e: {name}: {times[name]} s", file=sys.stderr, flush=True)


def events(ns: str = NS) -> str:
    return kubectl("-n", ns, "get", "events", "--sort-by=.lastTimestamp", check=False)[-4000:]


# -- the photo set --------------------------------------------------------------------------------------
def photo_archive(work: Path, posed: bool = False) -> tuple[Path, str]:
    """The example room's photos and its cube model, without their poses (the Scene runs COLMAP), or with
    them (posed.tar.gz: no reconstruct stage)."""
    photos = work / "photos"
    if not photos.exists():
        subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", "example", str(photos)], check=True,
                       capture_output=True)
    tgz = work / "site" / ("posed.tar.gz" if posed else "room.tar.gz")
    tgz.parent.mkdir(exist_ok=True)
    with tarfile.open(tgz, "w:gz") as t:
        t.add(photos / "images", "images")
        t.add(photos / "assets", "assets")
        if posed:
            t.add(photos / "transforms.json", "transforms.json")
    return tgz, hashlib.sha256(tgz.read_bytes()).hexdigest()


SCENE = """apiVersion: instantxr.dev/v1alpha1
kind: Scene
metadata: {{name: room, namespace: {ns}}}
spec:
  photos: {{url: "http://{ip}:{port}/room.tar.gz", sha256: {sha}}}
  assets:
  - name: cube
    source: photos/assets/cube.glb
    transform: {{translation: [0.05, 0.74, 0.05], rotation: [0, 0.2588, 0, 0.9659], scale: 0.5}}
  training: {{steps: {train}}}
  storage: {{size: 1Gi}}
"""

# A Scene whose training asks for a GPU this node does not have: its train pod is never scheduled.
GPU_SCENE = """apiVersion: instantxr.dev/v1alpha1
kind: Scene
metadata: {{name: gpu, namespace: {ns}}}
spec:
  photos: {{url: "http://{ip}:{port}/posed.tar.gz", sha256: {sha}, hasPoses: true}}
  training: {{steps: 100}}
  resources: {{limits: {{nvidia.com/gpu: 1}}}}
  storage: {{size: 1Gi}}
"""

SESSION = """apiVersion: instantxr.dev/v1alpha1
kind: XRSession
metadata: {{name: walk, namespace: {ns}}}
spec:
  sceneRef: room
  renderers: 2
  eyeWidth: {w}
  fps: 10
"""


def wait_scene_ready(timeout: float) -> dict:
    """The Scene once Ready; each phase's first sight goes into times["scene phases"]."""
    t0, phases = time.monotonic(), times.setdefault("scene phases", {})
    seen = times.setdefault("training progress", [])

    def ready():
        s = get("scene", "room")
        phase = (s or {}).get("status", {}).get("phase")
        p = (s or {}).get("status", {}).get("progress")
        if p and (not seen or seen[-1]["step"] != p["step"]):
            seen.append({k: p.get(k) for k in ("step", "steps", "psnr", "secondsLeft")})
            print(f"e2e:   training progress {seen[-1]}", file=sys.stderr, flush=True)
        if phase == "Failed":
            raise Failed(f"e2e: the Scene failed: {json.dumps(s['status'], indent=1)}\n{events()}")
        if phase and phase not in phases:
            phases[phase] = round(time.monotonic() - t0, 1)
            print(f"e2e:   Scene {phase} at {phases[phase]} s", file=sys.stderr, flush=True)
        return s if phase == "Ready" else None

    return wait_for("Scene Ready", ready, timeout, 2, events)


def check_unschedulable() -> None:
    """The GPU Scene's train pod cannot be scheduled: the Scene says so (phase and condition, the scheduler's
    own message), instead of "Training"."""
    def stuck():
        s = get("scene", "gpu") or {}
        return s if s.get("status", {}).get("phase") == "Pending: Unschedulable" else None

    s = wait_for("the GPU Scene Pending: Unschedulable", stuck, 180, 1, events)
    c = next(c for c in s["status"]["conditions"] if c["type"] == "Trained")
    if c["reason"] != "Unschedulable" or "nvidia.com/gpu" not in c["message"]:
        raise Failed(f"e2e: the unschedulable train pod's condition: {c}")
    pod = json.loads(kubectl("-n", NS, "get", "pods", "-o", "json",
                             "-l", "instantxr.dev/scene=gpu,app.kubernetes.io/component=scene-train"))["items"]
    print(f"e2e: GPU Scene: {s['status']['phase']}: {c['message']}", file=sys.stderr)
    times["unschedulable"] = {"message": c["message"], "pods": [p["metadata"]["name"] for p in pod]}
    kubectl("-n", NS, "delete", "scene", "gpu", "--wait=true")


def job_times() -> dict[str, float]:
    """Each stage Job's run time, from its start to its completion (what the pods took)."""
    from datetime import datetime

    out = {}
    for j in json.loads(kubectl("-n", NS, "get", "jobs", "-o", "json"))["items"]:
        st = j.get("status", {})
        if st.get("startTime") and st.get("completionTime"):
            t = [datetime.fromisoformat(st[k].replace("Z", "+00:00")) for k in ("startTime", "completionTime")]
            out[j["metadata"]["labels"].get("instantxr.dev/stage", j["metadata"]["name"])] = (t[1] - t[0]).seconds
    return out


def volume_path(claim: str) -> Path:
    pvc = get("pvc", claim)
    pv = json.loads(kubectl("get", "pv", pvc["spec"]["volumeName"], "-o", "json"))
    return Path(pv["spec"]["hostPath"]["path"])


# -- what must be gone -----------------------------------------------------------------------------------
def leftovers() -> list[str]:
    left = []
    for ns in (NS, SYSTEM):
        if get("namespace", ns, ns="default"):
            left.append(f"namespace {ns}")
    for kind in ("crd", "clusterrole", "clusterrolebinding"):
        for n in kubectl("get", kind, "-o", "name").split():
            if "instantxr" in n:
                left.append(n)
    if cluster.recycle_volumes():
        left.append("a bound PersistentVolume")
    def product_containers() -> list[str]:  # the kubelet removes a deleted pod's containers a little later
        ls = subprocess.run(in_ns("ctr", "--address", str(cluster.SOCK), "-n", "k8s.io", "containers", "ls"),
                            capture_output=True, text=True).stdout.splitlines()
        return [ln.split()[1] for ln in ls[1:] if ln.split()[1].startswith("docker.io/instantxr/")]

    try:
        wait_for("the pods' containers removed", lambda: not product_containers(), 90)
    except Failed:
        left.append(f"containers of {sorted(set(product_containers()))}")
    return left


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    t_all = time.monotonic()
    with stage("cluster up"):
        cluster.up()
    work = Path(tempfile.mkdtemp(prefix="instantxr-e2e-"))
    server = None
    try:
        clean_start()
        with stage("helm install"):
            r = helm("install", RELEASE, str(ROOT / "charts/instantxr"), "-n", SYSTEM, "--create-namespace",
                     "-f", str(Path(__file__).parent / "e2e-values.yaml"), "--wait", "--timeout", "3m", check=False)
            if r.returncode != 0:
                raise Failed(f"e2e: helm install failed: {r.stderr}\n{events(SYSTEM)}")
        with stage("helm upgrade"):  # the CRDs are templates: an upgrade applies them (crds/ never would)
            r = helm("upgrade", RELEASE, str(ROOT / "charts/instantxr"), "-n", SYSTEM, "-f",
                     str(Path(__file__).parent / "e2e-values.yaml"), "--wait", "--timeout", "3m", check=False)
            crd = json.loads(kubectl("get", "crd", "xrsessions.instantxr.dev", "-o", "json"))
            if r.returncode != 0 or crd["metadata"]["annotations"].get("meta.helm.sh/release-name") != RELEASE:
                raise Failed(f"e2e: helm upgrade failed or left the CRDs out: {r.stderr}")
        with stage("photos"):
            tgz, sha = photo_archive(work)
            _, posed_sha = photo_archive(work, posed=True)
            server = subprocess.Popen(in_ns(sys.executable, "-m", "http.server", "-b", NODE_IP, str(PHOTO_PORT),
                                            "-d", str(tgz.parent)), stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
        with stage("scene"):
            kubectl("create", "namespace", NS)
            kubectl("apply", "-f", "-", input=SCENE.format(ns=NS, ip=NODE_IP, port=PHOTO_PORT, sha=sha,
                                                         train=TRAIN_STEPS))
            kubectl("apply", "-f", "-", input=GPU_SCENE.format(ns=NS, ip=NODE_IP, port=PHOTO_PORT, sha=posed_sha))
            s = wait_scene_ready(900)
        if len(times["training progress"]) < 2:
            raise Failed(f"e2e: the Scene's status showed no live training progress: {times['training progress']}")
        with stage("unschedulable"):
            check_unschedulable()
        times["scene jobs"] = job_times()
        m = s["status"].get("metrics", {})
        print(f"e2e: Scene Ready: {json.dumps(m)}", file=sys.stderr)
        if m.get("registeredImages", 0) < 32 or m.get("psnr", 0) < 20 or m.get("steps", 0) != TRAIN_STEPS:
            raise Failed(f"e2e: the Scene's metrics are not those of a trained room: {m}")
        times["scene metrics"] = m

        with stage("session"):
            kubectl("apply", "-f", "-", input=SESSION.format(ns=NS, w=EYE[0]))
            x = wait_for("XRSession Ready with 2 renderers", session_streaming("walk", 2), 600, 0.25, events)
        pods = json.loads(kubectl("-n", NS, "get", "pods", "-l", "instantxr.dev/session=walk", "-o", "json"))
        ready = [p["metadata"]["name"] for p in pods["items"] if any(
            c["type"] == "Ready" and c["status"] == "True" for c in p["status"].get("conditions", []))]
        print(f"e2e: session pods Ready: {ready}", file=sys.stderr)
        if len(ready) != 3:
            raise Failed(f"e2e: expected an encoder and 2 renderers Ready, got {ready}")

        with stage("stream"):
            url, service = check_stream(x)
        with stage("browser"):
            check_browser(url, service)
        pods = json.loads(kubectl("-n", NS, "get", "pods", "-l", "instantxr.dev/session=walk", "-o", "json"))
        restarts = {p["metadata"]["name"]: sum(c["restartCount"] for c in p["status"]["containerStatuses"])
                    for p in pods["items"]}
        if any(restarts.values()):
            raise Failed(f"e2e: session pods restarted while streaming: {restarts}\n{events()}")
        with stage("warm start"):
            time_warm_start()
        with stage("autoscale"):
            check_autoscale()
    finally:
        if server:
            server.terminate()
        shutil.rmtree(work, ignore_errors=True)
    with stage("delete"):
        delete_everything()
    left = leftovers()
    times["total"] = round(time.monotonic() - t_all, 1)
    (OUT / "e2e.json").write_text(json.dumps(times, indent=1))
    if left:
        raise Failed(f"e2e: left behind: {left}")
    print(f"e2e: passed in {times['total']} s; nothing left behind; times in {OUT / 'e2e.json'}", file=sys.stderr)


def client_spec(session: str, frames: int, timeout: float) -> dict:
    """What session_client.py needs to watch a session: its URL from the token Secret, at the Service's address
    (this test's own namespace has no cluster DNS: pods resolve the name, the host does not), looking from
    the scene's first camera."""
    import base64

    from instantxr.renderer.artifact import read_manifest, read_transforms
    from instantxr.renderer.camera import gl_projection
    from instantxr.renderer.daemon import scene_pose

    x = get("xrsession", session)
    url = base64.b64decode(get("secret", x["status"]["tokenSecret"])["data"]["url"]).decode()
    ip = get("service", session + "-encoder")["spec"]["clusterIP"]
    url = url.replace(url.split("//")[1].split("/")[0], f"{ip}:8080")
    scene = scene_folder()
    poses = read_transforms(scene / "transforms.json")
    c2w_xr = scene_pose(poses.frames[0].c2w, np.linalg.inv(read_manifest(scene).scene_from_xr))
    col = lambda m: np.asarray(m).T.reshape(-1).tolist()  # noqa: E731
    return {"url": url, "eye": list(EYE), "projection": col(gl_projection(poses.intrinsics.scaled(*EYE), 0.05, 100.0)),
            "c2w": col(c2w_xr), "frames": frames, "timeout": timeout}


def scene_folder() -> Path:
    claim, folder = get("scene", "room")["status"]["artifact"].removeprefix("pvc://").split("/", 1)
    return volume_path(claim) / folder  # the volume's folder on this node: the artifact the pods render


def client(spec: dict, out: Path, background: bool = False):
    """Runs session_client.py inside the cluster's network namespace: its result, or (background) the process."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.json").write_text(json.dumps(spec))
    cmd = in_ns(sys.executable, str(Path(__file__).parent / "session_client.py"), str(out / "spec.json"), str(out))
    if background:
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise Failed(f"e2e: the session client failed: {r.stdout}{r.stderr}")
    return json.loads((out / "result.json").read_text())


def check_stream(x: dict) -> tuple[str, str]:
    """The session streams what the artifact shows, and says how to reach it."""
    from instantxr.renderer.artifact import read_transforms
    from instantxr.renderer.compose import HybridScene
    from instantxr.renderer.daemon import start_view

    svc_name = x["metadata"]["name"] + "-encoder"
    reach = next(c for c in x["status"]["conditions"] if c["type"] == "Reachable")
    if x["status"]["url"] != "http://localhost:8080/" or \
            f"kubectl -n {NS} port-forward svc/{svc_name} 8080:8080" not in reach["message"]:
        raise Failed(f"e2e: the session does not say how to reach it: url {x['status']['url']}, {reach}")
    spec = client_spec(x["metadata"]["name"], 10, 300)  # a budget: CPU renderers are a slideshow
    res = client(spec, OUT / "client")
    url = spec["url"]
    scene = scene_folder()
    poses = read_transforms(scene / "transforms.json")
    k, c2w_scene = poses.intrinsics.scaled(*EYE), poses.frames[0].c2w
    print(f"e2e: client: {res}", file=sys.stderr)
    times["client"] = res
    if res["page_status"] != 200 or res["decoded"] < 10 or res["key_frames"] < 1:
        raise Failed(f"e2e: the session did not stream: {res}")
    frame = np.load(OUT / "client" / "frame.npy").astype(np.float32)
    hybrid = HybridScene(scene)
    truth = (hybrid.render(k, c2w_scene)["rgb"].numpy() * 255).astype(np.float32)
    errs = [float(np.abs(half - truth).mean()) for half in (frame[:, : EYE[0]], frame[:, EYE[0]:])]
    times["stream mean error /255"] = [round(e, 2) for e in errs]
    print(f"e2e: streamed eyes vs the artifact rendered here: mean error {errs} of 255", file=sys.stderr)
    if max(errs) > 12:
        raise Failed(f"e2e: the stream does not show the scene (mean error {errs} of 255)")
    # the renderers choose with the trained field (the first camera a person fits under), as here
    times["start view"] = start_view(scene, hybrid.field)
    return url, svc_name


WARM_SESSION = """apiVersion: instantxr.dev/v1alpha1
kind: XRSession
metadata: {{name: warm, namespace: {ns}}}
spec: {{sceneRef: room, renderers: 2, eyeWidth: {w}, fps: 10}}
"""

# Renderers of a known speed (a test pattern, 110 ms an eye: 220 ms of work a stereo frame): 10 fps takes
# 3 of them (13.6 fps; 2 give 9.1), and the autoscaler must find that.
AUTO_SESSION = """apiVersion: instantxr.dev/v1alpha1
kind: XRSession
metadata:
  name: auto
  namespace: {ns}
  annotations: {{instantxr.dev/test-pattern-ms: "110"}}
spec:
  sceneRef: room
  eyeWidth: {w}
  fps: 10
  autoscale: {{minRenderers: 1, maxRenderers: 4, targetFPS: 10}}
"""


def session_streaming(name: str, n: int):
    def ok():
        x = get("xrsession", name) or {}
        st = x.get("status", {})
        return x if st.get("phase") == "Ready" and st.get("readyRenderers") == n else None
    return ok


def time_warm_start() -> None:
    """A session on a Scene with warm renderers, its time to Ready and to its first frame, beside the cold
    session's; the pool replaces what it gave."""
    kubectl("-n", NS, "patch", "scene", "room", "--type", "merge", "-p", '{"spec": {"warmRenderers": 2}}')
    wait_for("2 warm renderers Ready", lambda: (get("scene", "room") or {}).get("status", {}).get(
        "warmRenderers") == 2, 300, 1, events)
    t0 = time.monotonic()
    kubectl("apply", "-f", "-", input=WARM_SESSION.format(ns=NS, w=EYE[0]))
    wait_for("the warm session Ready", session_streaming("warm", 2), 120, 0.25, events)
    ready_s = time.monotonic() - t0
    res = client(client_spec("warm", 1, 120), OUT / "warm-client")
    claimed = kubectl("-n", NS, "get", "pods", "-o", "name", "-l",
                      "instantxr.dev/session=warm,instantxr.dev/pooled=true")
    if len(claimed.split()) != 2 or res["decoded"] < 1:
        raise Failed(f"e2e: the warm session did not run on 2 warm renderers: {claimed!r}, {res}")
    warm = {"ready_s": round(ready_s, 2), "first_frame_s": res["first_frame_s"],
            "total_s": round(ready_s + res["first_frame_s"], 2)}
    cold = {"ready_s": times["session"], "first_frame_s": times["client"]["first_frame_s"],
            "total_s": round(times["session"] + times["client"]["first_frame_s"], 2)}
    times["start"] = {"warm": warm, "cold": cold}
    print(f"e2e: a session to its first frame: warm {warm}, cold {cold}", file=sys.stderr)
    kubectl("-n", NS, "delete", "xrsession", "warm", "--wait=true")
    wait_for("the pool replaced what it gave", lambda: (get("scene", "room") or {}).get("status", {}).get(
        "warmRenderers") == 2, 300, 1, events)
    kubectl("-n", NS, "patch", "scene", "room", "--type", "merge", "-p", '{"spec": {"warmRenderers": 0}}')


def check_autoscale() -> None:
    """Renderers of a known speed: the autoscaler converges on the fewest that hold 10 fps (3), stays, and with
    a maximum too small runs the maximum and says what the target needs."""
    kubectl("apply", "-f", "-", input=AUTO_SESSION.format(ns=NS, w=EYE[0]))
    wait_for("the autoscaled session's first renderer", session_streaming("auto", 1), 120, 0.5, events)
    viewer = client(client_spec("auto", 10**6, 240), OUT / "auto-client", background=True)
    seen, t0 = [], time.monotonic()

    def renderers():
        st = get("xrsession", "auto")["status"]
        n = (st.get("renderers"), st.get("readyRenderers"), st.get("deliveredFPS"))
        if not seen or seen[-1][1:] != n:
            seen.append((round(time.monotonic() - t0, 1), *n))
        return st
    try:
        wait_for("the autoscaler at 3 renderers", lambda: renderers().get("readyRenderers") == 3, 180, 1, events)
        deadline = time.monotonic() + 45  # a while at the target: no more, no fewer
        while time.monotonic() < deadline:
            st = renderers()
            time.sleep(1)
        if st.get("renderers") != 3 or st.get("deliveredFPS", 0) < 9:
            raise Failed(f"e2e: the autoscaler did not hold 10 fps with 3 renderers: {seen}")
        kubectl("-n", NS, "patch", "xrsession", "auto", "--type", "merge", "-p",
                '{"spec": {"autoscale": {"maxRenderers": 2}}}')
        limited = wait_for("ScalingLimited", lambda: next((c for c in renderers().get("conditions", [])
                                                           if c["type"] == "ScalingLimited" and c["status"] == "True"),
                                                          None), 90, 1, events)
        wait_for("2 renderers at the maximum", lambda: renderers().get("readyRenderers") == 2, 90, 1, events)
    finally:
        viewer.kill()
    times["autoscale"] = {"trajectory (s, wanted, ready, fps)": seen, "limited": limited["message"]}
    print(f"e2e: autoscale (s, wanted, ready, fps): {seen}; at max: {limited['message']}", file=sys.stderr)
    kubectl("-n", NS, "delete", "xrsession", "auto", "--wait=true")


def drive(url: str, scenario: str, *extra: str) -> dict:
    out = OUT / "browser" / scenario
    out.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(in_ns("node", str(ROOT / "web/tests/driver.mjs"), "--url", url, "--scenario", scenario,
                             "--out", str(out), *extra), cwd=ROOT / "web", capture_output=True, text=True, timeout=240)
    res = json.loads((out / "result.json").read_text()) if (out / "result.json").exists() else {}
    if r.returncode != 0 or not res.get("ok"):
        raise Failed(f"e2e: the browser ({scenario}) failed: {res.get('failure')}\n{r.stderr[-2000:]}")
    return res


def check_browser(url: str, service: str) -> None:
    """The real web client: Debian's Chromium (headless, in the namespace) opens the session URL. At the
    Service's plain-http address the page must say why it cannot play (browsers give WebCodecs and WebXR to
    secure pages only: https through the Ingress, or localhost); through `kubectl port-forward`, as someone
    without an Ingress would reach it, it loads three.js from the encoder pod, decodes and draws."""
    res = drive(url, "insecure")
    print(f"e2e: browser at {url.split('?')[0]}: {res['message']!r}", file=sys.stderr)
    port = 18080
    fwd = subprocess.Popen(in_ns(str(cluster.KUBE_BIN / "kubectl"), "--kubeconfig", str(DIR / "admin.kubeconfig"),
                                 "-n", NS, "port-forward", f"svc/{service}", f"{port}:8080"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if "Forwarding from" not in fwd.stdout.readline():
            raise Failed(f"e2e: kubectl port-forward did not start: {fwd.stderr.read()}")
        local = f"http://127.0.0.1:{port}/?" + url.split("?", 1)[1]
        res = drive(local, "still", "--frames", "3", "--seconds", "120")
    finally:
        fwd.terminate()
    times["browser"] = {"config": res["config"], "summary": res["summary"]}
    # the encoder has no scene: the renderers told it where a desktop viewer begins (the first camera)
    want, got = times["start view"], res["config"].get("start")
    camera = np.array(res["camera"]).reshape(4, 4).T[:3, 3]
    if not got or not np.allclose(got["position"], want["position"], atol=1e-3) or \
            not np.allclose(camera, want["position"], atol=1e-3):
        raise Failed(f"e2e: the page did not start at the scene's first camera {want}: config {got}, camera {camera}")
    # "N of M renderers": M comes to the encoder from the session's mounted ConfigMap (spec.renderers)
    if (res.get("renderers") or {}).get("expected") != 2:
        raise Failed(f"e2e: the page was not told the session has 2 renderers: {res.get('renderers')}")
    print(f"e2e: browser through port-forward: {res['summary']}, renderers {res['renderers']}", file=sys.stderr)


def helm(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(in_ns(HELM, "--kubeconfig", str(DIR / "admin.kubeconfig"), *args), check=check,
                          capture_output=True, text=True)


def clean_start() -> None:
    """What an interrupted earlier run left (the cluster's etcd outlives it), removed the way a user would."""
    if helm("status", RELEASE, "-n", SYSTEM, check=False).returncode == 0 or get("namespace", NS, "default"):
        print("e2e: removing what an earlier run left", file=sys.stderr)
        for kind in ("xrsessions", "scenes"):
            kubectl("-n", NS, "delete", kind, "--all", "--wait=true", "--timeout=120s", check=False)
        helm("uninstall", RELEASE, "-n", SYSTEM, "--wait", check=False)
    for crd in kubectl("get", "crd", "-o", "name").split():
        if crd.endswith(".instantxr.dev"):
            kubectl("delete", crd, "--wait=true")
    kubectl("delete", "namespace", NS, SYSTEM, "--ignore-not-found", "--wait=true", "--timeout=120s")
    cluster.recycle_volumes()


def delete_everything() -> None:
    kubectl("-n", NS, "delete", "xrsession", "walk", "--wait=true", "--timeout=120s")
    wait_for("the session's pods gone", lambda: not kubectl("-n", NS, "get", "pods", "-l",
             "instantxr.dev/session=walk", "-o", "name"), 120)
    kubectl("-n", NS, "delete", "scene", "room", "--wait=true", "--timeout=120s")
    wait_for("the Scene's Jobs and volume claim gone", lambda: not kubectl(
        "-n", NS, "get", "jobs,pods,pvc", "-o", "name"), 120)
    helm("uninstall", RELEASE, "-n", SYSTEM, "--wait", "--timeout", "2m")
    # helm leaves the CRDs (the chart's crds.keep: a reinstall keeps everyone's Scenes); a full removal deletes them
    kept = [c for c in kubectl("get", "crd", "-o", "name").split() if c.endswith(".instantxr.dev")]
    if len(kept) != 2:
        raise Failed(f"e2e: helm uninstall took the CRDs (crds.keep): {kept}")
    for crd in kubectl("get", "crd", "-o", "name").split():
        if crd.endswith(".instantxr.dev"):
            kubectl("delete", crd, "--wait=true")
    kubectl("delete", "namespace", NS, SYSTEM, "--wait=true", "--timeout=120s")


if __name__ == "__main__":
    main()
