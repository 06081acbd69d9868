# Default values for the InstantXR chart. Every key is checked by values.schema.json: a mistyped key fails.

# -- The operator's image.
image:
  repository: instantxr/operator
  # -- Defaults to the chart's appVersion.
  tag: ""
  pullPolicy: IfNotPresent

# -- Images of the pods the operator makes (stage Jobs and renderers use the renderer image).
workloadImages:
  encoder:
    repository: instantxr/encoder
    tag: ""
  renderer:
    repository: instantxr/renderer
    tag: ""
  # -- Never for images imported into the nodes' runtime (air-gapped clusters, the test cluster).
  pullPolicy: IfNotPresent

# -- Secrets for pulling the operator's image.
imagePullSecrets: []

# -- The CRDs (Scene, XRSession) are templates, so `helm upgrade` upgrades them (Helm never upgrades a chart's
# crds/ folder). README.md, "The Helm chart", says how a release made before this adopts its CRDs.
crds:
  # -- Install and upgrade the CRDs with the release; false when they are managed apart (kubectl apply
  # --server-side -f charts/instantxr/files/crds/).
  install: true
  # -- Annotate them helm.sh/resource-policy: keep: `helm uninstall` (or install: false) then leaves them, and
  # every Scene and XRSession with them; delete them by hand to remove everything.
  keep: true

# -- Operator replicas; with more than one, leader election picks the one that reconciles.
replicaCount: 1
leaderElection: true

# -- Resources of the operator's container.
resources:
  requests: {cpu: 50m, memory: 64Mi}
  limits: {memory: 256Mi}

# -- Annotations of the operator's pod.
podAnnotations: {}
# -- Labels added to the operator's pod (its own app.kubernetes.io labels win).
podLabels: {}
# -- The operator pod's security context (its image runs as 65532).
podSecurityContext:
  runAsNonRoot: true
  runAsUser: 65532
  runAsGroup: 65532
  seccompProfile: {type: RuntimeDefault}
# -- The operator container's security context.
securityContext:
  allowPrivilegeEscalation: false
  readOnlyRootFilesystem: true
  capabilities: {drop: [ALL]}

# -- Where the operator's pod runs.
nodeSelector: {}
tolerations: []
affinity: {}

# -- What every pod the operator makes gets (stage Jobs, encoders, renderers), in the Scenes' and sessions'
# namespaces. Changing these changes running sessions' pods: they restart, ending their streams.
workloadPods:
  # -- Secrets for pulling the workload images ([{name: regcred}]): a pod reads them from its own namespace,
  # so each namespace with Scenes or XRSessions needs a copy.
  imagePullSecrets: []
  # -- Added to the pods' annotations.
  annotations: {}
  # -- Added to the pods' labels; app.kubernetes.io/* and instantxr.dev/* are the operator's own (its selectors
  # and NetworkPolicies find pods by them) and refused.
  labels: {}
  # -- Replaces the pods' security context when given; {} keeps the operator's: non-root as uid, gid and fsGroup
  # 1000 (the images' user), the runtime's default seccomp profile.
  podSecurityContext: {}
  # -- Replaces every container's security context when given; {} keeps the operator's: no privilege
  # escalation, a read-only root filesystem, every capability dropped.
  securityContext: {}

# -- Renderer pods (one per XRSession renderer).
renderer:
  # -- auto uses CUDA when the pod has a GPU, else the CPU.
  device: auto
  # -- Applied to renderer pods whose XRSession names none.
  resources:
    limits:
      nvidia.com/gpu: 1
  # -- Where renderer pods run (GPU nodes, say); also stage Jobs and encoders that give none of their own.
  nodeSelector: {}
  # -- The renderers' tolerations (a GPU node's taint); also those of Jobs and encoders that give none.
  tolerations: []

# -- Each session's encoder (H.264, the stream's order, the page).
encoder:
  # -- Its CPU request keeps it answering on a busy node: a starved encoder fails its probes and is restarted,
  # ending the session for every viewer.
  resources:
    requests: {cpu: 500m, memory: 256Mi}
    limits: {memory: 1Gi}
  # -- Where encoders run; {} = renderer.nodeSelector (what encoders got before this key). An encoder needs
  # no GPU: {pool: cpu}, say, keeps them off the GPU nodes.
  nodeSelector: {}
  # -- [] = renderer.tolerations.
  tolerations: []

# -- Each Scene's stage Jobs (fetch, reconstruct, train, assets).
jobs:
  # -- Resources of the fetch and assets stages and of the init steps (pose import, align); reconstruct and
  # train take their Scene's spec.resources.
  resources: {}
  # -- Where stage Jobs run; {} = renderer.nodeSelector (training wants the GPU nodes too).
  nodeSelector: {}
  # -- [] = renderer.tolerations.
  tolerations: []

# -- Scenes' volumes: the storage class used when a Scene names none ("" = the cluster's default).
storageClassName: ""

ingress:
  # -- The ingress class of XRSessions that ask for an Ingress and name no class.
  className: ""
  # -- Sessions that ask for an Ingress and name no host get NAME-NAMESPACE.<domain> (a wildcard DNS record
  # and certificate cover them all); "" = each session must give its host.
  domain: ""

networkPolicies:
  # -- Per session: renderers take traffic only from their own encoder and talk only to it; only the
  # encoder's client port is open. Per Scene: its Jobs take no traffic and reach only DNS and the addresses
  # fetch may reach (below). Needs a CNI that enforces NetworkPolicy.
  enabled: true

fetch:
  # -- Let Scenes' photo and asset URLs reach private addresses (10/8, 172.16/12, 192.168/16, fc00::/7):
  # an in-cluster object store. Loopback and link-local (cloud metadata) are refused whatever this says.
  allowPrivateNetworks: false

metrics:
  # -- The operator's Prometheus endpoint (controller-runtime metrics) behind a Service.
  enabled: true
  port: 8080
  # -- A Prometheus Operator ServiceMonitor (monitoring.coreos.com/v1) for that Service; its CRD must be
  # installed. Needs metrics.enabled.
  serviceMonitor:
    # -- Off by default: where the Prometheus Operator's CRDs are missing, the install would fail.
    enabled: false
    # -- How often Prometheus scrapes the operator.
    interval: 30s
    # -- Labels added to the ServiceMonitor: the ones your Prometheus's serviceMonitorSelector picks
    # (release: prometheus, say).
    labels: {}

# -- Labels added to every object of the release.
commonLabels: {}
