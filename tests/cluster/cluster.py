"""A single-node Kubernetes cluster on this machine for the end-to-end test: etcd, kube-apiserver,
kube-controller-manager, kube-scheduler, kube-proxy, containerd and a kubelet, all inside a network namespace
of its own (`ixr`), so nothing of it touches the host's network, and nothing is ever pulled: registry hosts
point at a closed loopback port and every image is imported into containerd from a local archive. Like a real
cluster it has a DNS (CoreDNS, tests/cluster/dns) and a default storage class (`local`: hostPath volumes made
here, recycled by `recycle_volumes` once released).

    python tests/cluster/cluster.py up      # prints the kubeconfig path once the node is Ready
    python tests/cluster/cluster.py down
    python tests/cluster/cluster.py run -- kubectl get nodes    # a command inside the namespace

Kubernetes v1.37.2 comes from tests/cluster/kube/build.sh, etcd, containerd, runc and the CNI plugins from
Debian. State lives in $CLUSTER_DIR (default /var/lib/instantxr-cluster); run as root.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import textwrap
import time
from pathlib import Path

NETNS = "ixr"
NODE_IP = "10.250.0.1"
NODE = "ixr-node"
SERVICE_CIDR, FIRST_SERVICE_IP, DNS_IP = "10.96.0.0/24", "10.96.0.1", "10.96.0.10"
POD_CIDR, POD_GATEWAY = "10.244.0.0/24", "10.244.0.1"
DIR = Path(os.environ.get("CLUSTER_DIR", "/var/lib/instantxr-cluster"))
KUBE_BIN = Path(os.environ.get("KUBE_BIN", Path.home() / ".cache/instantxr/kube-v1.37.2"))
IMAGES = Path(os.environ.get("IMAGES", Path.home() / ".cache/instantxr/images"))  # OCI archives to import
RUN = Path("/run/instantxr-cluster")
HERE = Path(__file__).resolve().parent
VOLUMES, VOLUME_SIZE = 4, "20Gi"  # the storage class's volumes: enough for two Scenes and a photo claim
POD_UID = 1000  # the uid the project's pods run as: hostPath volumes ignore fsGroup, so each volume is theirs
SOCK = RUN / "containerd.sock"
CLOSED = "http://127.0.0.1:9"  # where every registry points: nothing listens, nothing is pulled
COMPONENTS = ["etcd", "kube-apiserver", "kube-controller-manager", "kube-scheduler", "containerd", "kubelet",
              "kube-proxy"]


def sh(*cmd: str, check: bool = True, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if check and r.returncode != 0:
        raise SystemExit(f"cluster: {' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()[-2000:]}")
    return r


HTTP_GET = "import sys, urllib.request; print(urllib.request.urlopen(sys.argv[1], timeout=2).read().decode())"


def in_ns(*cmd: str) -> list[str]:
    # nsenter, not `ip netns exec`: that one remounts /sys, hiding the cgroup mounts the kubelet needs
    return ["nsenter", f"--net=/run/netns/{NETNS}", *cmd]


# -- certificates ----------------------------------------------------------------------------------------
def cert(name: str, cn: str, org: str | None = None, sans: list[str] | None = None) -> None:
    """A key and a certificate signed by the cluster's CA (openssl)."""
    pki = DIR / "pki"
    key, crt, csr = pki / f"{name}.key", pki / f"{name}.crt", pki / f"{name}.csr"
    if crt.exists():
        return
    subj = f"/CN={cn}" + (f"/O={org}" if org else "")
    sh("openssl", "req", "-new", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr), "-subj", subj)
    ext = pki / f"{name}.ext"
    lines = ["basicConstraints=CA:FALSE", "keyUsage=digitalSignature,keyEncipherment",
             "extendedKeyUsage=serverAuth,clientAuth"]
    if sans:
        lines.append("subjectAltName=" + ",".join(sans))
    ext.write_text("\n".join(lines) + "\n")
    sh("openssl", "x509", "-req", "-in", str(csr), "-CA", str(pki / "ca.crt"), "-CAkey", str(pki / "ca.key"),
       "-CAcreateserial", "-days", "30", "-out", str(crt), "-extfile", str(ext))


def pki() -> None:
    p = DIR / "pki"
    p.mkdir(parents=True, exist_ok=True)
    if not (p / "ca.crt").exists():
        sh("openssl", "req", "-x509", "-new", "-newkey", "rsa:2048", "-nodes", "-keyout", str(p / "ca.key"),
           "-out", str(p / "ca.crt"), "-days", "30", "-subj", "/CN=instantxr-test-cluster-ca")
    if not (p / "sa.key").exists():
        sh("openssl", "genrsa", "-out", str(p / "sa.key"), "2048")
        sh("openssl", "rsa", "-in", str(p / "sa.key"), "-pubout", "-out", str(p / "sa.pub"))
    cert("apiserver", "kube-apiserver", sans=[f"IP:{NODE_IP}", "IP:127.0.0.1", f"IP:{FIRST_SERVICE_IP}",
         "DNS:kubernetes", "DNS:kubernetes.default", "DNS:kubernetes.default.svc", "DNS:localhost"])
    cert("apiserver-kubelet-client", "kube-apiserver-kubelet-client", "system:masters")
    cert("admin", "admin", "system:masters")
    cert("controller-manager", "system:kube-controller-manager")
    cert("scheduler", "system:kube-scheduler")
    cert("kube-proxy", "system:kube-proxy")
    cert("kubelet", f"system:node:{NODE}", "system:nodes")
    cert("kubelet-serving", NODE, sans=[f"IP:{NODE_IP}", f"DNS:{NODE}"])


def kubeconfig(name: str) -> Path:
    p = DIR / "pki"
    path = DIR / f"{name}.kubeconfig"
    cfg = {
        "apiVersion": "v1", "kind": "Config", "current-context": "ixr",
        "clusters": [{"name": "ixr", "cluster": {"server": f"https://{NODE_IP}:6443",
                                                 "certificate-authority": str(p / "ca.crt")}}],
        "users": [{"name": name, "user": {"client-certificate": str(p / f"{name}.crt"),
                                          "client-key": str(p / f"{name}.key")}}],
        "contexts": [{"name": "ixr", "context": {"cluster": "ixr", "user": name}}],
    }
    path.write_text(json.dumps(cfg, indent=1))  # JSON is YAML
    return path


# -- configuration files ---------------------------------------------------------------------------------
def configs() -> None:
    (DIR / "cni").mkdir(parents=True, exist_ok=True)
    (DIR / "cni" / "10-bridge.conflist").write_text(json.dumps({
        "cniVersion": "1.0.0", "name": "ixr",
        "plugins": [{"type": "bridge", "bridge": "cni0", "isGateway": True, "ipMasq": False, "hairpinMode": True,
                     "ipam": {"type": "host-local", "ranges": [[{"subnet": POD_CIDR, "gateway": POD_GATEWAY}]],
                              "routes": [{"dst": "0.0.0.0/0"}]}},
                    {"type": "portmap", "capabilities": {"portMappings": True}}]}, indent=1))
    mirrors = "\n".join(f'      [plugins."io.containerd.grpc.v1.cri".registry.mirrors."{h}"]\n'
                        f'        endpoint = ["{CLOSED}"]'
                        for h in ("docker.io", "registry.k8s.io", "ghcr.io", "quay.io", "gcr.io", "localhost"))
    (DIR / "containerd.toml").write_text(textwrap.dedent(f"""\
        version = 2
        root = "{DIR}/containerd"
        state = "{RUN}/containerd-state"
        [grpc]
          address = "{SOCK}"
        [plugins."io.containerd.grpc.v1.cri"]
          sandbox_image = "registry.k8s.io/pause:3.10"
          restrict_oom_score_adj = true
          [plugins."io.containerd.grpc.v1.cri".containerd]
            snapshotter = "overlayfs"
            default_runtime_name = "runc"
            [plugins."io.containerd.grpc.v1.cri".containerd.runtimes.runc]
              runtime_type = "io.containerd.runc.v2"
          [plugins."io.containerd.grpc.v1.cri".cni]
            bin_dir = "/usr/lib/cni"
            conf_dir = "{DIR}/cni"
          [plugins."io.containerd.grpc.v1.cri".registry]
            [plugins."io.containerd.grpc.v1.cri".registry.mirrors]
        """) + mirrors + "\n")
    # the node's own resolver (pods with dnsPolicy Default, CoreDNS itself): nothing outside to ask
    (DIR / "resolv.conf").write_text("nameserver 127.0.0.1\n")
    p = DIR / "pki"
    (DIR / "kubelet.yaml").write_text(json.dumps({
        "apiVersion": "kubelet.config.k8s.io/v1beta1", "kind": "KubeletConfiguration",
        "cgroupDriver": "cgroupfs", "failCgroupV1": False, "failSwapOn": False,
        "containerRuntimeEndpoint": f"unix://{SOCK}",
        "authentication": {"anonymous": {"enabled": False}, "webhook": {"enabled": True},
                           "x509": {"clientCAFile": str(p / "ca.crt")}},
        "authorization": {"mode": "Webhook"},
        "tlsCertFile": str(p / "kubelet-serving.crt"), "tlsPrivateKeyFile": str(p / "kubelet-serving.key"),
        "resolvConf": str(DIR / "resolv.conf"), "clusterDNS": [DNS_IP], "clusterDomain": "cluster.local",
        "address": NODE_IP, "healthzBindAddress": "127.0.0.1",
        "imageGCHighThresholdPercent": 100, "imageGCLowThresholdPercent": 99,  # never evict imported images
        "evictionHard": {"memory.available": "100Mi", "nodefs.available": "1%", "imagefs.available": "1%"},
        "serializeImagePulls": False, "podPidsLimit": 4096, "maxPods": 60,
    }, indent=1))
    (DIR / "kube-proxy.yaml").write_text(json.dumps({
        "apiVersion": "kubeproxy.config.k8s.io/v1alpha1", "kind": "KubeProxyConfiguration", "mode": "iptables",
        "clientConnection": {"kubeconfig": str(DIR / "kube-proxy.kubeconfig")}, "hostnameOverride": NODE,
        "clusterCIDR": POD_CIDR, "conntrack": {"maxPerCore": 0},  # leave the host's conntrack table alone
        "iptables": {"masqueradeAll": True}, "bindAddress": NODE_IP, "metricsBindAddress": "127.0.0.1:10249",
        "healthzBindAddress": "127.0.0.1:10256",
    }, indent=1))


def commands() -> dict[str, list[str]]:
    p, k = DIR / "pki", KUBE_BIN
    return {
        "etcd": ["etcd", "--data-dir", str(DIR / "etcd"), "--listen-client-urls", "http://127.0.0.1:2379",
                 "--advertise-client-urls", "http://127.0.0.1:2379", "--listen-peer-urls", "http://127.0.0.1:2380"],
        "kube-apiserver": [
            str(k / "kube-apiserver"), "--etcd-servers", "http://127.0.0.1:2379", "--bind-address", "0.0.0.0",
            "--advertise-address", NODE_IP, "--secure-port", "6443", "--tls-cert-file", str(p / "apiserver.crt"),
            "--tls-private-key-file", str(p / "apiserver.key"), "--client-ca-file", str(p / "ca.crt"),
            "--kubelet-client-certificate", str(p / "apiserver-kubelet-client.crt"),
            "--kubelet-client-key", str(p / "apiserver-kubelet-client.key"),
            "--kubelet-certificate-authority", str(p / "ca.crt"),
            "--service-account-issuer", "https://kubernetes.default.svc", "--service-account-key-file",
            str(p / "sa.pub"), "--service-account-signing-key-file", str(p / "sa.key"),
            "--service-cluster-ip-range", SERVICE_CIDR, "--authorization-mode", "Node,RBAC",
            "--allow-privileged=false", "--profiling=false", "--kubelet-preferred-address-types", "InternalIP"],
        "kube-controller-manager": [
            str(k / "kube-controller-manager"), "--kubeconfig", str(DIR / "controller-manager.kubeconfig"),
            "--root-ca-file", str(p / "ca.crt"), "--service-account-private-key-file", str(p / "sa.key"),
            "--cluster-signing-cert-file", str(p / "ca.crt"), "--cluster-signing-key-file", str(p / "ca.key"),
            "--use-service-account-credentials", "--leader-elect=false", "--bind-address", "127.0.0.1",
            "--service-cluster-ip-range", SERVICE_CIDR],
        "kube-scheduler": [str(k / "kube-scheduler"), "--kubeconfig", str(DIR / "scheduler.kubeconfig"),
                           "--leader-elect=false", "--bind-address", "127.0.0.1"],
        "containerd": ["containerd", "--config", str(DIR / "containerd.toml")],
        "kubelet": [str(k / "kubelet"), "--config", str(DIR / "kubelet.yaml"), "--kubeconfig",
                    str(DIR / "kubelet.kubeconfig"), "--node-ip", NODE_IP, "--hostname-override", NODE,
                    "--root-dir", str(DIR / "kubelet")],
        "kube-proxy": [str(k / "kube-proxy"), "--config", str(DIR / "kube-proxy.yaml")],
    }


# -- processes -------------------------------------------------------------------------------------------
def start(name: str, cmd: list[str]) -> None:
    log = open(DIR / "logs" / f"{name}.log", "ab")
    pr = subprocess.Popen(in_ns(*cmd), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    (RUN / f"{name}.pid").write_text(str(pr.pid))


def running(name: str) -> bool:
    f = RUN / f"{name}.pid"
    if not f.exists():
        return False
    try:
        os.kill(int(f.read_text()), 0)
        return True
    except (ProcessLookupError, ValueError):
        return False


def kubectl(*args: str, check: bool = True, input: str | None = None) -> subprocess.CompletedProcess:
    return sh(*in_ns(str(KUBE_BIN / "kubectl"), "--kubeconfig", str(DIR / "admin.kubeconfig"), *args), check=check,
              input=input)


def wait(what: str, ok, timeout: float, log: str | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ok():
            return
        time.sleep(0.5)
    tail = (DIR / "logs" / f"{log}.log").read_text()[-3000:] if log else ""
    raise SystemExit(f"cluster: {what} not ready after {timeout:.0f} s\n{tail}")


def network() -> None:
    if NETNS not in sh("ip", "netns", "list").stdout.split():
        sh("ip", "netns", "add", NETNS)
    sh(*in_ns("ip", "link", "set", "lo", "up"))
    if sh(*in_ns("ip", "link", "show", "ixr0"), check=False).returncode != 0:
        sh(*in_ns("ip", "link", "add", "ixr0", "type", "bridge"))  # an address of its own (no dummy module here)
        sh(*in_ns("ip", "addr", "add", f"{NODE_IP}/24", "dev", "ixr0"))
        sh(*in_ns("ip", "link", "set", "ixr0", "up"))
        sh(*in_ns("ip", "route", "add", "default", "dev", "ixr0"))  # a route for service IPs: into nothing
    sh(*in_ns("sysctl", "-qw", "net.ipv4.ip_forward=1"))


def up(timeout: float = 180.0) -> Path:
    for d in ("logs", "kubelet"):
        (DIR / d).mkdir(parents=True, exist_ok=True)
    RUN.mkdir(parents=True, exist_ok=True)
    pki()
    for n in ("admin", "controller-manager", "scheduler", "kube-proxy", "kubelet"):
        kubeconfig(n)
    configs()
    network()
    cmds = commands()
    t0 = time.monotonic()

    def step(name, ready=None, timeout=60.0):
        if name in cmds and not running(name):
            start(name, cmds[name])
        if ready:
            wait(name, ready, timeout, log=name if name in cmds else None)
        print(f"cluster: {name} up ({time.monotonic() - t0:.1f} s)", file=sys.stderr)

    step("etcd", lambda: '"health":"true"' in sh(*in_ns(sys.executable, "-c", HTTP_GET, "http://127.0.0.1:2379/health"),
                                                  check=False).stdout.replace(" ", ""))
    step("kube-apiserver", lambda: kubectl("get", "--raw", "/readyz", check=False).returncode == 0, 90)
    step("kube-controller-manager")
    step("kube-scheduler")
    step("containerd", lambda: SOCK.exists())
    import_images(IMAGES)
    step("kubelet", lambda: kubectl("get", "node", NODE, "-o", "jsonpath={.status.conditions[?(@.type==\"Ready\")]"
                                    ".status}", check=False).stdout.strip() == "True", timeout)
    step("kube-proxy")
    kubectl("apply", "-f", str(HERE / "dns" / "coredns.yaml"))
    storage()
    step("dns", lambda: kubectl("-n", "kube-system", "get", "deploy", "coredns", "-o",
                                "jsonpath={.status.availableReplicas}", check=False).stdout.strip() == "1", 60)
    print(f"cluster: ready in {time.monotonic() - t0:.1f} s; kubeconfig {DIR / 'admin.kubeconfig'} "
          f"(run commands inside with: {sys.argv[0]} run -- ...)", file=sys.stderr)
    return DIR / "admin.kubeconfig"


def import_images(folder: Path) -> None:
    """Every OCI archive in folder into containerd's k8s.io namespace (what the kubelet sees), skipping those
    it holds already (the renderer's is gigabytes). A replaced tag's old layers go to containerd's GC."""
    ctr = ["ctr", "--address", str(SOCK), "-n", "k8s.io", "images"]
    have = {tuple(ln.split()[:3:2]) for ln in sh(*ctr, "ls").stdout.splitlines()[1:]}  # (ref, digest)
    for tar in sorted(folder.glob("*.tar")) if folder.is_dir() else []:
        if tar.name == "base.tar":
            continue  # only other images stand on it
        with tarfile.open(tar) as t:
            index = json.load(t.extractfile("index.json"))
        refs = {(m["annotations"]["org.opencontainers.image.ref.name"], m["digest"]) for m in index["manifests"]}
        if not refs <= have:
            t0 = time.monotonic()
            sh(*ctr, "import", "--all-platforms", str(tar))
            print(f"cluster: imported {tar.name} ({tar.stat().st_size / 2**20:.0f} MiB, "
                  f"{time.monotonic() - t0:.0f} s)", file=sys.stderr)


# -- storage ---------------------------------------------------------------------------------------------
def volume(i: int) -> dict:
    return {"apiVersion": "v1", "kind": "PersistentVolume",
            "metadata": {"name": f"local-{i}", "labels": {"instantxr.dev/test-cluster": "storage"}},
            "spec": {"storageClassName": "local", "capacity": {"storage": VOLUME_SIZE},
                     "accessModes": ["ReadWriteOnce", "ReadWriteMany"],
                     "persistentVolumeReclaimPolicy": "Retain",
                     "hostPath": {"path": str(DIR / "volumes" / f"local-{i}"), "type": "Directory"}}}


def storage() -> None:
    """The default storage class and its volumes (no provisioner: a fixed set of hostPath volumes)."""
    kubectl("apply", "-f", "-", input=json.dumps({
        "apiVersion": "storage.k8s.io/v1", "kind": "StorageClass",
        "metadata": {"name": "local", "annotations": {"storageclass.kubernetes.io/is-default-class": "true"}},
        "provisioner": "kubernetes.io/no-provisioner", "volumeBindingMode": "Immediate",
        "reclaimPolicy": "Retain"}))
    recycle_volumes()


def recycle_volumes() -> list[str]:
    """Make missing volumes and empty released ones (what a provisioner's Delete policy would do); returns
    the volumes still bound."""
    got = json.loads(kubectl("get", "pv", "-l", "instantxr.dev/test-cluster=storage", "-o", "json").stdout)
    phase = {pv["metadata"]["name"]: pv["status"].get("phase") for pv in got["items"]}
    bound = []
    for i in range(VOLUMES):
        name = f"local-{i}"
        if phase.get(name) in ("Bound", "Pending", "Available"):
            bound += [name] if phase[name] == "Bound" else []
            continue
        if name in phase:  # Released or Failed: its data goes with it
            kubectl("delete", "pv", name, "--wait=true")
        path = DIR / "volumes" / name
        shutil.rmtree(path, ignore_errors=True)
        path.mkdir(parents=True)
        os.chown(path, POD_UID, POD_UID)
        kubectl("create", "-f", "-", input=json.dumps(volume(i)))
    return bound


def stop(name: str, grace: float = 5.0) -> None:
    f = RUN / f"{name}.pid"
    if not f.exists():
        return
    pid = int(f.read_text())
    try:
        os.killpg(pid, signal.SIGTERM)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            os.kill(pid, 0)
            time.sleep(0.2)
        os.killpg(pid, signal.SIGKILL)  # the apiserver, say, drains for a minute on SIGTERM: not here
    except ProcessLookupError:
        pass
    f.unlink()


def down() -> None:
    # the kubelet first (it would restart containers), then every container while containerd can still kill them
    stop("kubelet")
    if SOCK.exists():
        ctr = ["ctr", "--address", str(SOCK), "-n", "k8s.io"]
        for task in sh(*ctr, "tasks", "ls", "-q", check=False).stdout.split():
            sh(*ctr, "tasks", "kill", "-a", "-s", "SIGKILL", task, check=False)
        time.sleep(1)
    for name in reversed(COMPONENTS):
        stop(name)
    sh("pkill", "-9", "-f", f"containerd-shim.*{RUN}", check=False)
    mounts = [ln.split()[1] for ln in Path("/proc/mounts").read_text().splitlines()
              if ln.split()[1].startswith((str(DIR), str(RUN)))]
    for m in sorted(mounts, key=len, reverse=True):
        sh("umount", "-l", m, check=False)
    # the pods' network namespaces (containerd's CNI names them cni-...; nothing else here makes any)
    for ns in sh("ip", "netns", "list").stdout.split():
        if ns == NETNS or ns.startswith("cni-"):
            sh("ip", "netns", "delete", ns, check=False)
    shutil.rmtree(RUN, ignore_errors=True)
    print("cluster: down", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("action", choices=["up", "down", "run", "wipe"])
    ap.add_argument("cmd", nargs=argparse.REMAINDER)
    a = ap.parse_args()
    if a.action == "up":
        print(up())
    elif a.action == "down":
        down()
    elif a.action == "wipe":
        down()
        shutil.rmtree(DIR, ignore_errors=True)
    else:
        cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
        env = {**os.environ, "KUBECONFIG": str(DIR / "admin.kubeconfig"), "PATH": f"{KUBE_BIN}:{os.environ['PATH']}"}
        sys.exit(subprocess.call(in_ns(*cmd), env=env))


if __name__ == "__main__":
    main()
