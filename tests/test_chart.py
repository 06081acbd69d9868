"""The Helm chart: lint, the schema refusing mistyped values, values reaching the objects, and a snapshot of
what the defaults render (UPDATE_SNAPSHOTS=1 rewrites it after a deliberate change)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CHART = ROOT / "charts" / "instantxr"
SNAPSHOT = ROOT / "tests" / "chart" / "default.yaml"
CACHE = Path(os.environ.get("CACHE", Path.home() / ".cache" / "instantxr"))
HELM = os.environ.get("HELM") or shutil.which("helm") or str(CACHE / "bin" / "helm-v4.3.2")
OPERATOR = ROOT / ".build" / "bin" / "instantxr-operator"

pytestmark = pytest.mark.skipif(not Path(HELM).exists(), reason=f"no helm at {HELM} (make deps builds it)")


def helm(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run([HELM, *args], capture_output=True, text=True)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def render(*sets: str) -> list[dict]:
    args = [a for s in sets for a in ("--set", s)]
    out = helm("template", "xr", str(CHART), "--namespace", "instantxr-system", *args).stdout
    return [d for d in yaml.safe_load_all(out) if d]


def find(docs: list[dict], kind: str, name: str | None = None) -> dict | None:
    return next((d for d in docs if d["kind"] == kind and (name is None or d["metadata"]["name"] == name)), None)


def test_lint_is_clean():
    r = helm("lint", "--strict", str(CHART))
    assert "0 chart(s) failed" in r.stdout


def test_the_defaults_render_as_the_snapshot():
    out = helm("template", "xr", str(CHART), "--namespace", "instantxr-system").stdout
    if os.environ.get("UPDATE_SNAPSHOTS"):
        SNAPSHOT.write_text(out)
    assert out == SNAPSHOT.read_text(), "the chart's output changed: check it, then UPDATE_SNAPSHOTS=1"


@pytest.mark.parametrize("value, says", [("replicaCount=0", "replicaCount"), ("imagee.tag=x", "imagee"),
                                         ("renderer.device=tpu", "/renderer/device"),
                                         ("workloadImages.pullPolicy=Sometimes", "pullPolicy"),
                                         ("metrics.port=70000", "/metrics/port"),
                                         ("ingress.domain=Not_A.Domain", "/ingress/domain"),
                                         ("crds.instal=false", "'instal'"), ("jobs.nodeselector.a=b", "'nodeselector'"),
                                         ("workloadPods.label.a=b", "'label'"),
                                         ("workloadPods.securityContext.readOnlyRootFs=false", "'readOnlyRootFs'"),
                                         ("podSecurityContext.runAsUsr=1", "'runAsUsr'"),
                                         ("metrics.serviceMonitor.enable=true", "'enable'"),
                                         ("metrics.serviceMonitor.interval=soon", "/metrics/serviceMonitor/interval"),
                                         # the operator's own labels: its selectors find its pods by them
                                         ("workloadPods.labels.app\\.kubernetes\\.io/name=x", "app.kubernetes.io/name"),
                                         ("workloadPods.labels.instantxr\\.dev/session=x", "instantxr.dev/session")])
def test_the_schema_refuses_mistyped_values(value, says):
    r = helm("template", "xr", str(CHART), "--set", value, check=False)
    assert r.returncode != 0 and says in r.stderr, r.stderr


def operator_config(docs) -> dict:
    return yaml.safe_load(find(docs, "ConfigMap")["data"]["config.yaml"])


def test_values_reach_the_operator_and_its_pods():
    docs = render("workloadImages.renderer.tag=v9", "workloadImages.pullPolicy=Never", "renderer.device=cuda",
                  "renderer.resources.limits.nvidia\\.com/gpu=2", "renderer.nodeSelector.gpu=a100",
                  "storageClassName=fast", "ingress.className=nginx", "image.tag=v7",
                  "encoder.resources.requests.cpu=2", "ingress.domain=xr.example.org",
                  "fetch.allowPrivateNetworks=true")
    cfg = operator_config(docs)
    w = cfg["workloads"]
    assert w["encoder"]["resources"] == {"requests": {"cpu": 2, "memory": "256Mi"}, "limits": {"memory": "1Gi"}}
    assert cfg["rendererImage"] == "instantxr/renderer:v9" and cfg["encoderImage"] == "instantxr/encoder:0.1.0"
    assert cfg["imagePullPolicy"] == "Never" and cfg["rendererDevice"] == "cuda"
    assert w["renderer"]["resources"]["limits"]["nvidia.com/gpu"] == 2
    assert all(w[k]["nodeSelector"] == {"gpu": "a100"} for k in w), "encoders and Jobs go where renderers do by default"
    assert cfg["storageClassName"] == "fast" and cfg["ingressClassName"] == "nginx" and cfg["networkPolicies"]
    assert cfg["ingressDomain"] == "xr.example.org" and cfg["fetchAllowPrivateNetworks"] is True
    assert operator_config(render())["fetchAllowPrivateNetworks"] is False, "private addresses are opt-in"
    dep = find(docs, "Deployment")
    c = dep["spec"]["template"]["spec"]["containers"][0]
    assert c["image"] == "instantxr/operator:v7" and "--leader-elect=true" in c["args"]
    assert c["securityContext"]["readOnlyRootFilesystem"] and dep["spec"]["template"]["spec"]["securityContext"][
        "runAsNonRoot"]
    assert "checksum/config" in dep["spec"]["template"]["metadata"]["annotations"], "a values change restarts it"


def test_the_rendered_configuration_is_what_the_operator_reads(tmp_path):
    if not OPERATOR.exists():
        pytest.skip(f"{OPERATOR} not built (make deps)")
    cfg = tmp_path / "config.yaml"
    cfg.write_text(find(render("renderer.tolerations[0].key=gpu", "renderer.tolerations[0].operator=Exists",
                               "fetch.allowPrivateNetworks=true", *WORKLOAD_PODS), "ConfigMap")["data"]["config.yaml"])
    r = subprocess.run([str(OPERATOR), "--config", str(cfg), "--check-config"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    seen = yaml.safe_load(r.stdout)
    w = seen["workloads"]
    assert w["renderer"]["tolerations"] == [{"key": "gpu", "operator": "Exists"}] and seen["networkPolicies"] is True
    assert w["jobs"]["tolerations"] == w["renderer"]["tolerations"] and w["encoder"]["nodeSelector"] == {"pool": "cpu"}
    assert w["jobs"]["resources"] == {"limits": {"memory": "2Gi"}}
    assert seen["fetchAllowPrivateNetworks"] is True, "the operator reads the chart's fetch switch"
    assert seen["imagePullSecrets"] == [{"name": "regcred"}] and seen["podLabels"] == {"team": "xr"}
    assert seen["podSecurityContext"] == {"runAsUser": 4242} and seen["securityContext"] == {"privileged": False}
    cfg.write_text("rendererImage: x\nrendererImagee: y\n")
    r = subprocess.run([str(OPERATOR), "--config", str(cfg), "--check-config"], capture_output=True, text=True)
    assert r.returncode == 2 and "rendererImagee" in r.stderr, "a mistyped key in the config file is refused"


WORKLOAD_PODS = ("workloadPods.imagePullSecrets[0].name=regcred", "workloadPods.annotations.team/owner=xr",
                 "workloadPods.labels.team=xr", "workloadPods.podSecurityContext.runAsUser=4242",
                 "workloadPods.securityContext.privileged=false", "encoder.nodeSelector.pool=cpu",
                 "jobs.resources.limits.memory=2Gi")


def test_what_every_workload_pod_gets_reaches_the_operator():
    cfg = operator_config(render(*WORKLOAD_PODS))
    assert cfg["imagePullSecrets"] == [{"name": "regcred"}] and cfg["podAnnotations"] == {"team/owner": "xr"}
    assert cfg["podLabels"] == {"team": "xr"}
    assert cfg["podSecurityContext"] == {"runAsUser": 4242} and cfg["securityContext"] == {"privileged": False}
    w = cfg["workloads"]
    assert w["encoder"]["nodeSelector"] == {"pool": "cpu"} and w["renderer"]["nodeSelector"] == {}
    assert w["jobs"]["resources"] == {"limits": {"memory": "2Gi"}}
    cfg = operator_config(render())
    assert "podSecurityContext" not in cfg and "securityContext" not in cfg, "none given: the operator's defaults"


def test_the_operators_own_pod_takes_its_values():
    docs = render("podAnnotations.a=b", "podLabels.team=xr", "podLabels.app\\.kubernetes\\.io/component=mine",
                  "podSecurityContext.runAsUser=1234", "securityContext.readOnlyRootFilesystem=false",
                  "imagePullSecrets[0].name=regcred")
    dep = find(docs, "Deployment")
    pod = dep["spec"]["template"]
    assert pod["metadata"]["annotations"]["a"] == "b" and "checksum/config" in pod["metadata"]["annotations"]
    assert pod["metadata"]["labels"]["team"] == "xr"
    assert pod["metadata"]["labels"]["app.kubernetes.io/component"] == "operator", "its selector's labels win"
    assert dep["spec"]["selector"]["matchLabels"].items() <= pod["metadata"]["labels"].items()
    assert pod["spec"]["securityContext"]["runAsUser"] == 1234 and pod["spec"]["securityContext"]["runAsNonRoot"]
    c = pod["spec"]["containers"][0]
    assert c["securityContext"]["readOnlyRootFilesystem"] is False and c["securityContext"]["capabilities"]
    assert pod["spec"]["imagePullSecrets"] == [{"name": "regcred"}]


def test_the_crds_are_templates_helm_upgrades_and_uninstall_keeps():
    docs = render()
    crds = {d["metadata"]["name"]: d for d in docs if d["kind"] == "CustomResourceDefinition"}
    files = {yaml.safe_load(f.read_text())["metadata"]["name"]: yaml.safe_load(f.read_text())
             for f in sorted((CHART / "files" / "crds").glob("*.yaml"))}
    assert set(crds) == set(files) == {"scenes.instantxr.dev", "xrsessions.instantxr.dev"}
    for name, crd in crds.items():
        assert crd["spec"] == files[name]["spec"], f"{name}: rendered as generated"
        assert crd["metadata"]["annotations"]["helm.sh/resource-policy"] == "keep"
        assert crd["metadata"]["annotations"]["controller-gen.kubebuilder.io/version"]
        assert crd["metadata"]["labels"]["app.kubernetes.io/managed-by"] == "Helm"
    assert not (CHART / "crds").exists(), "Helm installs a crds/ folder once and never upgrades it"
    assert not [d for d in render("crds.install=false") if d["kind"] == "CustomResourceDefinition"]
    kept = [d for d in render("crds.keep=false") if d["kind"] == "CustomResourceDefinition"]
    assert len(kept) == 2 and not any("helm.sh/resource-policy" in d["metadata"]["annotations"] for d in kept)


def test_the_service_monitor_renders_only_when_asked():
    assert find(render(), "ServiceMonitor") is None
    sm = find(render("metrics.serviceMonitor.enabled=true", "metrics.serviceMonitor.interval=15s",
                     "metrics.serviceMonitor.labels.release=prometheus", "metrics.port=9090"), "ServiceMonitor")
    assert sm["apiVersion"] == "monitoring.coreos.com/v1" and sm["metadata"]["labels"]["release"] == "prometheus"
    assert sm["spec"]["endpoints"] == [{"port": "metrics", "path": "/metrics", "interval": "15s"}]
    service = find(render("metrics.port=9090"), "Service")
    assert sm["spec"]["selector"]["matchLabels"].items() <= service["metadata"]["labels"].items()
    assert sm["spec"]["namespaceSelector"] == {"matchNames": ["instantxr-system"]}
    r = helm("template", "xr", str(CHART), "--set", "metrics.serviceMonitor.enabled=true", "--set",
             "metrics.enabled=false", check=False)
    assert r.returncode != 0 and "needs metrics.enabled" in r.stderr


def test_push_tags_and_pushes_the_three_images():
    """`make images push REGISTRY=...`, printed (make -n), never run: no test reaches a registry."""
    r = subprocess.run(["make", "-n", "push", "REGISTRY=registry.example.com:5000/team", "TAG=0.1.0"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    to = "registry.example.com:5000/team/instantxr/$name:0.1.0"
    assert "TAG=0.1.0 images/build.sh operator encoder renderer" in r.stdout, "the images are built first"
    assert "for name in operator encoder renderer" in r.stdout
    assert f"buildah tag docker.io/instantxr/$name:0.1.0 {to}" in r.stdout
    assert f"buildah push {to} docker://{to}" in r.stdout
    r = subprocess.run(["make", "-n", "push"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode != 0 and "give the registry" in r.stderr


def test_switches_leave_their_objects_out():
    docs = render("networkPolicies.enabled=false", "leaderElection=false", "metrics.enabled=false")
    assert find(docs, "NetworkPolicy") is None and find(docs, "Role") is None and find(docs, "Service") is None
    assert operator_config(docs)["networkPolicies"] is False
    args = find(docs, "Deployment")["spec"]["template"]["spec"]["containers"][0]["args"]
    assert "--metrics-bind-address=0" in args and "--leader-elect=false" in args


CONTROLLER_GEN = CACHE / "bin" / "controller-gen-v0.23.0"


@pytest.mark.skipif(not CONTROLLER_GEN.exists(), reason="no controller-gen (make deps-k8s builds it)")
def test_the_cluster_role_is_the_generated_one(tmp_path):
    """The chart's ClusterRole against rules generated now from the reconcilers' markers (not against the file
    it was rendered from, which could not fail), and what those rules must never grant."""
    subprocess.run([str(CONTROLLER_GEN), "rbac:roleName=instantxr-operator", "paths=./internal/...",
                    f"output:rbac:dir={tmp_path}"], cwd=ROOT / "operator", check=True, capture_output=True)
    role = yaml.safe_load((tmp_path / "role.yaml").read_text())
    assert find(render(), "ClusterRole")["rules"] == role["rules"]
    verbs = {(g, r): set(rule["verbs"]) for rule in role["rules"] for g in rule["apiGroups"] for r in rule["resources"]}
    assert verbs[("instantxr.dev", "scenes")] == {"get", "list", "watch"}, "scenes are read; only status is written"
    # pods: never created (Jobs, ReplicaSets and Deployments do that); patched and deleted only to claim a
    # Scene's warm renderer for a session and to delete it when the session is done with it
    assert "create" not in verbs[("", "pods")] and "escalate" not in verbs[("", "pods")]
    assert "delete" not in verbs[("", "secrets")], "the garbage collector deletes a session's token Secret"
    assert not any("*" in r["verbs"] or "*" in r["resources"] for r in role["rules"])


def test_every_object_carries_the_release_labels():
    for d in render():
        labels = d["metadata"].get("labels", {})
        assert labels.get("app.kubernetes.io/instance") == "xr" and labels.get("helm.sh/chart") == "instantxr-0.1.0", d


def test_the_images_pin_what_the_project_pins():
    """The images install from their own short lists (images/*/requirements.txt); every pin there must be the
    version the project itself is tested with."""
    def pins(path):
        lines = (ln.split("#")[0].strip() for ln in path.read_text().splitlines())
        return dict(ln.split("==") for ln in lines if ln)

    project = pins(ROOT / "requirements.txt")
    for image in ("encoder", "renderer"):
        own = pins(ROOT / "images" / image / "requirements.txt")
        assert own and all(project.get(k) == v for k, v in own.items()), \
            {k: (v, project.get(k)) for k, v in own.items() if project.get(k) != v}
