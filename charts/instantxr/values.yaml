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

# -- Operator replicas; with more than one, leader election picks the one that reconciles.
replicaCount: 1
leaderElection: true

# -- Resources of the operator's container.
resources:
  requests: {cpu: 50m, memory: 64Mi}
  limits: {memory: 256Mi}

nodeSelector: {}
tolerations: []
affinity: {}

# -- Renderer pods (one per XRSession renderer) and training Jobs.
renderer:
  # -- auto uses CUDA when the pod has a GPU, else the CPU.
  device: auto
  # -- Applied to renderer pods whose XRSession names none.
  resources:
    limits:
      nvidia.com/gpu: 1
  # -- Where renderer and stage pods run (GPU nodes, say).
  nodeSelector: {}
  tolerations: []

# -- Each session's encoder (H.264, the stream's order, the page).
encoder:
  # -- Its CPU request keeps it answering on a busy node: a starved encoder fails its probes and is restarted,
  # ending the session for every viewer.
  resources:
    requests: {cpu: 500m, memory: 256Mi}
    limits: {memory: 1Gi}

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

# -- Labels added to every object of the release.
commonLabels: {}
