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
    out = helm("template", "xr", str(CHART), "--namespace", "instantxr-system", "--include-crds").stdout
    if os.environ.get("UPDATE_SNAPSHOTS"):
        SNAPSHOT.write_text(out)
    assert out == SNAPSHOT.read_text(), "the chart's output changed: check it, then UPDATE_SNAPSHOTS=1"


@pytest.mark.parametrize("value, says", [("replicaCount=0", "replicaCount"), ("imagee.tag=x", "imagee"),
                                         ("renderer.device=tpu", "/renderer/device"),
                                         ("workloadImages.pullPolicy=Sometimes", "pullPolicy"),
                                         ("metrics.port=70000", "/metrics/port"),
                                         ("ingress.domain=Not_A.Domain", "/ingress/domain")])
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
    assert cfg["encoderResources"] == {"requests": {"cpu": 2, "memory": "256Mi"}, "limits": {"memory": "1Gi"}}
    assert cfg["rendererImage"] == "instantxr/renderer:v9" and cfg["encoderImage"] == "instantxr/encoder:0.1.0"
    assert cfg["imagePullPolicy"] == "Never" and cfg["rendererDevice"] == "cuda"
    assert cfg["rendererResources"]["limits"]["nvidia.com/gpu"] == 2 and cfg["nodeSelector"] == {"gpu": "a100"}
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
                               "fetch.allowPrivateNetworks=true"), "ConfigMap")["data"]["config.yaml"])
    r = subprocess.run([str(OPERATOR), "--config", str(cfg), "--check-config"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    seen = yaml.safe_load(r.stdout)
    assert seen["tolerations"] == [{"key": "gpu", "operator": "Exists"}] and seen["networkPolicies"] is True
    assert seen["fetchAllowPrivateNetworks"] is True, "the operator reads the chart's fetch switch"
    cfg.write_text("rendererImage: x\nrendererImagee: y\n")
    r = subprocess.run([str(OPERATOR), "--config", str(cfg), "--check-config"], capture_output=True, text=True)
    assert r.returncode == 2 and "rendererImagee" in r.stderr, "a mistyped key in the config file is refused"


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
    assert "delete" not in verbs[("", "pods")] and "create" not in verbs[("", "pods")]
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
