---
# Source: instantxr/templates/networkpolicy.yaml
# The operator takes traffic only on its metrics and probe ports; each session's own policies are made by the
# operator beside the session (renderers reachable only from their encoder).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: xr-instantxr-operator
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: instantxr
      app.kubernetes.io/instance: xr
      app.kubernetes.io/component: operator
  policyTypes: [Ingress]
  ingress:
    - ports:
        - {port: 8081}
        - {port: 8080}

---
# Source: instantxr/templates/serviceaccount.yaml
apiVersion: v1
kind: ServiceAccount
metadata:
  name: xr-instantxr-operator
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0

---
# Source: instantxr/templates/configmap.yaml
# What the operator puts in the pods it makes (read by the operator at start: --config).
apiVersion: v1
kind: ConfigMap
metadata:
  name: xr-instantxr-operator
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
data:
  config.yaml: |
    rendererImage: "instantxr/renderer:0.1.0"
    encoderImage: "instantxr/encoder:0.1.0"
    imagePullPolicy: IfNotPresent
    rendererDevice: auto
    # Each kind of pod in full: encoders and Jobs place as renderers do unless they say otherwise.
    workloads:
      encoder:
        resources:
          limits:
            memory: 1Gi
          requests:
            cpu: 500m
            memory: 256Mi
        nodeSelector:
          {}
        tolerations:
          []
      renderer:
        resources:
          limits:
            nvidia.com/gpu: 1
        nodeSelector:
          {}
        tolerations:
          []
      jobs:
        resources:
          {}
        nodeSelector:
          {}
        tolerations:
          []
    imagePullSecrets:
      []
    podAnnotations:
      {}
    podLabels:
      {}
    ingressClassName: ""
    ingressDomain: ""
    storageClassName: ""
    networkPolicies: true
    fetchAllowPrivateNetworks: false

---
# Source: instantxr/templates/crds.yaml
apiVersion: apiextensions.k8s.io/v1
kind: CustomResourceDefinition
metadata:
  annotations:
    controller-gen.kubebuilder.io/version: v0.23.0
    helm.sh/resource-policy: keep
  labels:
    app.kubernetes.io/component: operator
    app.kubernetes.io/instance: xr
    app.kubernetes.io/managed-by: Helm
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/version: 0.1.0
    helm.sh/chart: instantxr-0.1.0
  name: scenes.instantxr.dev
spec:
  group: instantxr.dev
  names:
    categories:
    - instantxr
    kind: Scene
    listKind: SceneList
    plural: scenes
    shortNames:
    - scn
    singular: scene
  scope: Namespaced
  versions:
  - additionalPrinterColumns:
    - jsonPath: .status.phase
      name: Phase
      type: string
    - jsonPath: .status.conditions[?(@.type=="Ready")].status
      name: Ready
      type: string
    - format: float
      jsonPath: .status.metrics.psnr
      name: PSNR
      type: number
    - jsonPath: .status.warmRenderers
      name: Warm
      priority: 1
      type: integer
    - jsonPath: .status.progress.step
      name: Step
      priority: 1
      type: integer
    - format: float
      jsonPath: .status.progress.psnr
      name: Val-PSNR
      priority: 1
      type: number
    - jsonPath: .status.progress.secondsLeft
      name: Left-s
      priority: 1
      type: integer
    - jsonPath: .status.job
      name: Job
      priority: 1
      type: string
    - jsonPath: .status.metrics.registeredImages
      name: Images
      priority: 1
      type: integer
    - jsonPath: .status.artifact
      name: Artifact
      priority: 1
      type: string
    - jsonPath: .metadata.creationTimestamp
      name: Age
      type: date
    name: v1alpha1
    schema:
      openAPIV3Schema:
        description: 'Scene is a place made walkable: photos (and glTF assets) in,
          a trained NeRF scene artifact out.'
        properties:
          apiVersion:
            description: |-
              APIVersion defines the versioned schema of this representation of an object.
              Servers should convert recognized schemas to the latest internal value, and
              may reject unrecognized values.
              More info: https://git.k8s.io/community/contributors/devel/sig-architecture/api-conventions.md#resources
            type: string
          kind:
            description: |-
              Kind is a string value representing the REST resource this object represents.
              Servers may infer this from the endpoint the client submits requests to.
              Cannot be updated.
              In CamelCase.
              More info: https://git.k8s.io/community/contributors/devel/sig-architecture/api-conventions.md#types-kinds
            type: string
          metadata:
            type: object
          spec:
            description: 'Spec is what to build: photos, assets, alignment and the
              training budget.'
            properties:
              alignment:
                description: Alignment corrects the scene's scale, origin and heading
                  in the headset's world.
                properties:
                  cameraHeight:
                    description: |-
                      CameraHeight is how high above the floor the photos were taken, in metres: the scale of a scene whose
                      floor reconstruct found (it assumes 1.5, a handheld capture).
                    maximum: 1000
                    minimum: 0.05
                    type: number
                  metresPerUnit:
                    description: MetresPerUnit sets the scene's scale directly, from
                      a distance you know.
                    maximum: 1000000
                    minimum: 1e-06
                    type: number
                  translation:
                    description: Translation moves the XR origin to this point, in
                      metres, in the frame reconstruct found.
                    items:
                      maximum: 10000
                      minimum: -10000
                      type: number
                    maxItems: 3
                    minItems: 3
                    type: array
                  yaw:
                    description: Yaw turns the XR frame about the vertical, in degrees.
                    maximum: 360
                    minimum: -360
                    type: number
                type: object
                x-kubernetes-validations:
                - message: give cameraHeight or metresPerUnit, not both
                  rule: '!(has(self.cameraHeight) && has(self.metresPerUnit))'
              assets:
                description: Assets are the glTF models standing in the scene, at
                  most 64, each with a unique name.
                items:
                  description: Asset is a glTF model placed in the scene.
                  properties:
                    name:
                      description: Name identifies the asset (clients move it by this
                        name).
                      maxLength: 63
                      pattern: ^[a-z0-9]([-a-z0-9]*[a-z0-9])?$
                      type: string
                    source:
                      description: Source is an http(s) URL of a .glb or .gltf file,
                        or a path inside the photo set (photos/...).
                      maxLength: 2048
                      minLength: 1
                      type: string
                    transform:
                      description: 'Transform places the model in the scene; empty:
                        at the XR origin, unrotated, at its own size.'
                      properties:
                        rotation:
                          description: Rotation quaternion x, y, z, w (normalised
                            when applied); default 0, 0, 0, 1.
                          items:
                            type: number
                          maxItems: 4
                          minItems: 4
                          type: array
                        scale:
                          description: Scale multiplies the model's own size (glTF
                            metres); default 1.
                          exclusiveMinimum: true
                          minimum: 0
                          type: number
                        translation:
                          description: Translation x, y, z in metres (y up, the floor
                            at y = 0); default 0, 0, 0.
                          items:
                            type: number
                          maxItems: 3
                          minItems: 3
                          type: array
                      type: object
                  required:
                  - name
                  - source
                  type: object
                maxItems: 64
                type: array
                x-kubernetes-list-map-keys:
                - name
                x-kubernetes-list-type: map
              photos:
                description: 'Photos of the place: an archive URL or a folder on a
                  volume.'
                properties:
                  hasPoses:
                    description: 'HasPoses says the photo set carries its camera poses
                      (transforms.json): structure from motion is skipped.'
                    type: boolean
                  pvc:
                    description: PVC holding the photo folder already (a folder of
                      images, optionally with transforms.json).
                    properties:
                      claimName:
                        description: ClaimName is the PersistentVolumeClaim, in the
                          Scene's namespace; it is mounted read-only.
                        minLength: 1
                        type: string
                      path:
                        description: 'Path of the folder inside the volume; empty:
                          the volume''s root.'
                        pattern: ^[^.][^\s]*$
                        type: string
                        x-kubernetes-validations:
                        - message: path must stay inside the volume
                          rule: '!self.contains(''..'')'
                    required:
                    - claimName
                    type: object
                  sha256:
                    description: SHA256 of the archive, hex; the download is refused
                      if it differs.
                    pattern: ^[a-f0-9]{64}$
                    type: string
                  url:
                    description: URL of a .tar.gz, .tar or .zip archive of the photos
                      (an images/ folder, optionally transforms.json).
                    maxLength: 2048
                    pattern: ^https?://[^\s/$.?#][^\s]*$
                    type: string
                type: object
                x-kubernetes-validations:
                - message: give exactly one of url or pvc
                  rule: has(self.url) != has(self.pvc)
                - message: an archive url needs its sha256
                  rule: '!has(self.url) || has(self.sha256)'
              resources:
                description: 'Resources of the reconstruct and train containers (GPUs
                  as nvidia.com/gpu limits); empty: none requested.'
                properties:
                  claims:
                    description: |-
                      Claims lists the names of resources, defined in spec.resourceClaims,
                      that are used by this container.

                      This field depends on the
                      DynamicResourceAllocation feature gate.

                      This field is immutable. It can only be set for containers.
                    items:
                      description: ResourceClaim references one entry in PodSpec.ResourceClaims.
                      properties:
                        name:
                          description: |-
                            Name must match the name of one entry in pod.spec.resourceClaims of
                            the Pod where this field is used. It makes that resource available
                            inside a container.
                          type: string
                        request:
                          description: |-
                            Request is the name chosen for a request in the referenced claim.
                            If empty, everything from the claim is made available, otherwise
                            only the result of this request.
                          type: string
                      required:
                      - name
                      type: object
                    type: array
                    x-kubernetes-list-map-keys:
                    - name
                    x-kubernetes-list-type: map
                  limits:
                    additionalProperties:
                      anyOf:
                      - type: integer
                      - type: string
                      pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
                      x-kubernetes-int-or-string: true
                    description: |-
                      Limits describes the maximum amount of compute resources allowed.
                      More info: https://kubernetes.io/docs/concepts/configuration/manage-resources-containers/
                    type: object
                  requests:
                    additionalProperties:
                      anyOf:
                      - type: integer
                      - type: string
                      pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
                      x-kubernetes-int-or-string: true
                    description: |-
                      Requests describes the minimum amount of compute resources required.
                      If Requests is omitted for a container, it defaults to Limits if that is explicitly specified,
                      otherwise to an implementation-defined value. Requests cannot exceed Limits.
                      More info: https://kubernetes.io/docs/concepts/configuration/manage-resources-containers/
                    type: object
                type: object
              storage:
                default: {}
                description: Storage is the Scene's volume.
                properties:
                  accessMode:
                    default: ReadWriteOnce
                    description: |-
                      AccessMode of the volume: ReadWriteOnce (default) keeps renderers on one node; ReadWriteMany lets them
                      spread.
                    enum:
                    - ReadWriteOnce
                    - ReadWriteMany
                    - ReadWriteOncePod
                    type: string
                  size:
                    anyOf:
                    - type: integer
                    - type: string
                    default: 10Gi
                    description: Size of the volume (photos, poses, weights, assets);
                      default 10Gi.
                    pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
                    x-kubernetes-int-or-string: true
                  storageClassName:
                    description: |-
                      StorageClassName of the volume; empty: the operator's (the chart's storageClassName), else the
                      cluster's default.
                    type: string
                type: object
              training:
                default:
                  duration: 10m
                description: Training bounds the NeRF's training; default 10 minutes.
                properties:
                  deadline:
                    description: |-
                      Deadline bounds the train stage's Job (its activeDeadlineSeconds), loading and saving included: past it
                      the pod is stopped and the Scene fails with DeadlineExceeded. Default: duration plus 30 minutes, else
                      24 hours. Changing it does not retrain a trained scene.
                    type: string
                    x-kubernetes-validations:
                    - message: deadline must be at least 1m
                      rule: duration(self) >= duration('1m')
                  duration:
                    description: Duration is the wall-clock budget of the optimisation,
                      e.g. "10m" (loading and saving not counted).
                    type: string
                    x-kubernetes-validations:
                    - message: duration must be positive
                      rule: duration(self) > duration('0s')
                  sampler:
                    description: |-
                      Sampler is where a ray's samples go: "grid", the occupancy grid (the default: what a ray crosses of
                      occupied space), or "proposal", a small density network's 16 per ray (sharper on real photos, see the
                      README's make bench-proposal; instantxr export's ONNX does not take it).
                    enum:
                    - grid
                    - proposal
                    type: string
                  steps:
                    description: Steps is the most optimiser steps to take (each a
                      batch of rays).
                    format: int64
                    maximum: 10000000
                    minimum: 1
                    type: integer
                  targetPSNR:
                    description: TargetPSNR stops training once the held-out photos'
                      PSNR reaches this, in dB.
                    maximum: 80
                    minimum: 1
                    type: number
                type: object
                x-kubernetes-validations:
                - message: give at least one of steps, duration or targetPSNR
                  rule: has(self.steps) || has(self.duration) || has(self.targetPSNR)
              warmRenderers:
                description: |-
                  WarmRenderers is how many renderer pods to keep loaded and Ready for this Scene once it is Ready: a new
                  XRSession takes them (each serves one session, and is replaced) instead of waiting for cold ones.
                  Default 0. They hold the renderer resources of the operator's configuration: a session that asks
                  for its own resources starts its own renderers.
                format: int32
                maximum: 16
                minimum: 0
                type: integer
            required:
            - photos
            type: object
          status:
            description: Status is what has been built, and what is running now.
            properties:
              artifact:
                description: 'Artifact is where the trained scene is: pvc://CLAIM/PATH.'
                type: string
              conditions:
                description: 'Conditions: PhotosReady, PosesReady, Trained, AssetsReady,
                  Ready and (while it holds) Failed.'
                items:
                  description: Condition contains details for one aspect of the current
                    state of this API Resource.
                  properties:
                    lastTransitionTime:
                      description: |-
                        lastTransitionTime is the last time the condition transitioned from one status to another.
                        This should be when the underlying condition changed.  If that is not known, then using the time when the API field changed is acceptable.
                      format: date-time
                      type: string
                    message:
                      description: |-
                        message is a human readable message indicating details about the transition.
                        This may be an empty string.
                      maxLength: 32768
                      type: string
                    observedGeneration:
                      description: |-
                        observedGeneration represents the .metadata.generation that the condition was set based upon.
                        For instance, if .metadata.generation is currently 12, but the .status.conditions[x].observedGeneration is 9, the condition is out of date
                        with respect to the current state of the instance.
                      format: int64
                      minimum: 0
                      type: integer
                    reason:
                      description: |-
                        reason contains a programmatic identifier indicating the reason for the condition's last transition.
                        Producers of specific condition types may define expected values and meanings for this field,
                        and whether the values are considered a guaranteed API.
                        The value should be a CamelCase string.
                        This field may not be empty.
                      maxLength: 1024
                      minLength: 1
                      pattern: ^[A-Za-z]([A-Za-z0-9_,:]*[A-Za-z0-9_])?$
                      type: string
                    status:
                      description: status of the condition, one of True, False, Unknown.
                      enum:
                      - "True"
                      - "False"
                      - Unknown
                      type: string
                    type:
                      description: type of condition in CamelCase or in foo.example.com/CamelCase.
                      maxLength: 316
                      pattern: ^([a-z0-9]([-a-z0-9]*[a-z0-9])?(\.[a-z0-9]([-a-z0-9]*[a-z0-9])?)*/)?(([A-Za-z0-9][-A-Za-z0-9_.]*)?[A-Za-z0-9])$
                      type: string
                  required:
                  - lastTransitionTime
                  - message
                  - reason
                  - status
                  - type
                  type: object
                type: array
                x-kubernetes-list-map-keys:
                - type
                x-kubernetes-list-type: map
              job:
                description: Job is the Job running now, if any.
                type: string
              metrics:
                description: Metrics are what the last training reported.
                properties:
                  psnr:
                    description: PSNR of the held-out photos rendered by the trained
                      scene, in dB.
                    type: number
                  registeredImages:
                    description: RegisteredImages is how many photos structure from
                      motion placed (or that carried their own poses).
                    format: int32
                    type: integer
                  steps:
                    description: Steps is how many optimiser steps it took.
                    format: int64
                    type: integer
                  trainingSeconds:
                    description: TrainingSeconds is how long the optimisation ran.
                    type: number
                type: object
              observedGeneration:
                description: ObservedGeneration is the spec generation this status
                  describes.
                format: int64
                type: integer
              phase:
                description: |-
                  Phase is the stage running (Fetching, Reconstructing, Training, PlacingAssets), Ready or Failed; a
                  stage's pod in trouble shows as "Pending: Unschedulable", "Training: OOMKilled" and so on.
                type: string
              progress:
                description: Progress of the training running now; cleared when it
                  ends.
                properties:
                  elapsedSeconds:
                    description: ElapsedSeconds of optimisation so far.
                    format: int64
                    type: integer
                  psnr:
                    description: PSNR of the held-out photos at the last validation,
                      in dB; 0 before the first.
                    type: number
                  secondsLeft:
                    description: |-
                      SecondsLeft is the estimate until the first budget (steps or duration) runs out; a target PSNR may end
                      it sooner.
                    format: int64
                    type: integer
                  step:
                    description: Step is the optimiser step reached.
                    format: int64
                    type: integer
                  steps:
                    description: Steps is the step budget; 0 when training is bounded
                      by time or quality only.
                    format: int64
                    type: integer
                  updated:
                    description: Updated is when the operator read this.
                    format: date-time
                    type: string
                required:
                - step
                - updated
                type: object
              stages:
                description: Stages are the stages' last runs, by name.
                items:
                  description: |-
                    StageStatus records a stage's last run: the hash of its inputs names its output folder, so a stage whose
                    inputs did not change is never run again.
                  properties:
                    done:
                      description: 'Done: the stage finished for these inputs.'
                      type: boolean
                    inputHash:
                      description: InputHash is the sha256 of the stage's inputs and
                        every earlier stage's.
                      type: string
                    job:
                      description: Job that ran (or runs) it.
                      type: string
                    name:
                      description: 'Name of the stage: fetch, reconstruct, train or
                        assets.'
                      type: string
                    skipped:
                      description: 'Skipped: nothing to do for these inputs (poses
                        given, no assets).'
                      type: boolean
                  required:
                  - inputHash
                  - name
                  type: object
                type: array
                x-kubernetes-list-map-keys:
                - name
                x-kubernetes-list-type: map
              warmRenderers:
                description: WarmRenderers is how many warm renderers are Ready for
                  a session to take.
                format: int32
                type: integer
            type: object
        required:
        - spec
        type: object
    served: true
    storage: true
    subresources:
      status: {}

---
# Source: instantxr/templates/crds.yaml
apiVersion: apiextensions.k8s.io/v1
kind: CustomResourceDefinition
metadata:
  annotations:
    controller-gen.kubebuilder.io/version: v0.23.0
    helm.sh/resource-policy: keep
  labels:
    app.kubernetes.io/component: operator
    app.kubernetes.io/instance: xr
    app.kubernetes.io/managed-by: Helm
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/version: 0.1.0
    helm.sh/chart: instantxr-0.1.0
  name: xrsessions.instantxr.dev
spec:
  group: instantxr.dev
  names:
    categories:
    - instantxr
    kind: XRSession
    listKind: XRSessionList
    plural: xrsessions
    shortNames:
    - xrs
    singular: xrsession
  scope: Namespaced
  versions:
  - additionalPrinterColumns:
    - jsonPath: .spec.sceneRef
      name: Scene
      type: string
    - jsonPath: .status.phase
      name: Phase
      type: string
    - jsonPath: .status.conditions[?(@.type=="Ready")].status
      name: Ready
      type: string
    - jsonPath: .status.readyRenderers
      name: Renderers
      type: integer
    - jsonPath: .status.renderers
      name: Wanted
      type: integer
    - jsonPath: .status.deliveredFPS
      name: FPS
      priority: 1
      type: number
    - jsonPath: .status.clients
      name: Clients
      priority: 1
      type: integer
    - jsonPath: .status.url
      name: URL
      type: string
    - jsonPath: .metadata.creationTimestamp
      name: Age
      type: date
    name: v1alpha1
    schema:
      openAPIV3Schema:
        description: 'XRSession streams a Ready Scene to headsets: an encoder pod
          and N renderer pods behind it.'
        properties:
          apiVersion:
            description: |-
              APIVersion defines the versioned schema of this representation of an object.
              Servers should convert recognized schemas to the latest internal value, and
              may reject unrecognized values.
              More info: https://git.k8s.io/community/contributors/devel/sig-architecture/api-conventions.md#resources
            type: string
          kind:
            description: |-
              Kind is a string value representing the REST resource this object represents.
              Servers may infer this from the endpoint the client submits requests to.
              Cannot be updated.
              In CamelCase.
              More info: https://git.k8s.io/community/contributors/devel/sig-architecture/api-conventions.md#types-kinds
            type: string
          metadata:
            type: object
          spec:
            description: 'Spec is the stream asked for: the scene, the renderers,
              the picture and when to stop.'
            properties:
              autoscale:
                description: |-
                  Autoscale sizes the renderers to hold a frame rate, between a minimum and a maximum, from the
                  encoder's measure of each frame's render work. A field rather than a form of renderers: a CRD's
                  schema cannot type one field as a number or an object.
                properties:
                  maxRenderers:
                    description: MaxRenderers is the most renderer pods the operator
                      may run for the session.
                    format: int32
                    maximum: 64
                    minimum: 1
                    type: integer
                  minRenderers:
                    default: 1
                    description: MinRenderers is the fewest renderer pods while a
                      client watches; default 1.
                    format: int32
                    maximum: 64
                    minimum: 1
                    type: integer
                  targetFPS:
                    description: TargetFPS is the frame rate to hold; default the
                      session's fps.
                    format: int32
                    maximum: 120
                    minimum: 1
                    type: integer
                required:
                - maxRenderers
                type: object
                x-kubernetes-validations:
                - message: minRenderers must not exceed maxRenderers
                  rule: self.minRenderers <= self.maxRenderers
              dynamicResolution:
                description: |-
                  DynamicResolution holds fps by coarsening the surround (the whole image with foveation off) while the
                  renderers fall behind, and refining it when they have time to spare.
                type: boolean
              eyeWidth:
                default: 640
                description: EyeWidth is the rendered width of one eye in pixels;
                  the height follows the headset's aspect.
                format: int32
                maximum: 4096
                minimum: 64
                type: integer
              foveation:
                default: "off"
                description: |-
                  Foveation: fixed foveated rendering, a full-resolution inset about each lens centre and a coarser
                  surround (low: inset radius 0.45 of the eye's width, surround every 1.5 px; medium: 0.35, 2; high: 0.25, 3).
                enum:
                - "off"
                - low
                - medium
                - high
                type: string
              fps:
                default: 30
                description: FPS is the frame rate the encoder paces the stream at;
                  default 30.
                format: int32
                maximum: 120
                minimum: 1
                type: integer
              idleTimeout:
                default: 5m
                description: 'IdleTimeout: with no client for this long the session
                  does what onIdle says.'
                type: string
              ingress:
                description: |-
                  Ingress exposes the session's page at an https host; without it the page is reached through
                  `kubectl port-forward` (status.url and the Ready condition say how).
                properties:
                  className:
                    description: |-
                      ClassName of the Ingress; empty: the operator's (the chart's ingress.className), else the cluster's
                      default class.
                    type: string
                  host:
                    description: |-
                      Host of the session's page; empty: NAME-NAMESPACE under the operator's ingress domain (the chart's
                      ingress.domain), and without one the session waits with a condition saying so.
                    pattern: ^[a-z0-9]([-a-z0-9.]*[a-z0-9])?$
                    type: string
                  tlsSecretName:
                    description: |-
                      TLSSecretName is the Secret with the TLS certificate for the host; empty: the ingress controller's
                      default certificate serves it (the page is always opened over https: WebXR needs it).
                    type: string
                type: object
              mode:
                default: frames
                description: |-
                  Mode is how the renderers share the work. frames (default): whole frames alternate over renderers
                  (throughput); tiles: each frame is split among them (latency).
                enum:
                - frames
                - tiles
                type: string
              onIdle:
                default: ScaleToZero
                description: 'OnIdle: ScaleToZero stops the renderers until a client
                  connects again; End ends the session.'
                enum:
                - ScaleToZero
                - End
                type: string
              renderers:
                default: 1
                description: |-
                  Renderers is the number of renderer pods; changing it scales the session live. With autoscale the
                  operator chooses instead (status.renderers).
                format: int32
                maximum: 64
                minimum: 0
                type: integer
              resources:
                description: Resources of each renderer pod (GPUs as nvidia.com/gpu
                  limits); the chart's defaults apply when empty.
                properties:
                  claims:
                    description: |-
                      Claims lists the names of resources, defined in spec.resourceClaims,
                      that are used by this container.

                      This field depends on the
                      DynamicResourceAllocation feature gate.

                      This field is immutable. It can only be set for containers.
                    items:
                      description: ResourceClaim references one entry in PodSpec.ResourceClaims.
                      properties:
                        name:
                          description: |-
                            Name must match the name of one entry in pod.spec.resourceClaims of
                            the Pod where this field is used. It makes that resource available
                            inside a container.
                          type: string
                        request:
                          description: |-
                            Request is the name chosen for a request in the referenced claim.
                            If empty, everything from the claim is made available, otherwise
                            only the result of this request.
                          type: string
                      required:
                      - name
                      type: object
                    type: array
                    x-kubernetes-list-map-keys:
                    - name
                    x-kubernetes-list-type: map
                  limits:
                    additionalProperties:
                      anyOf:
                      - type: integer
                      - type: string
                      pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
                      x-kubernetes-int-or-string: true
                    description: |-
                      Limits describes the maximum amount of compute resources allowed.
                      More info: https://kubernetes.io/docs/concepts/configuration/manage-resources-containers/
                    type: object
                  requests:
                    additionalProperties:
                      anyOf:
                      - type: integer
                      - type: string
                      pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
                      x-kubernetes-int-or-string: true
                    description: |-
                      Requests describes the minimum amount of compute resources required.
                      If Requests is omitted for a container, it defaults to Limits if that is explicitly specified,
                      otherwise to an implementation-defined value. Requests cannot exceed Limits.
                      More info: https://kubernetes.io/docs/concepts/configuration/manage-resources-containers/
                    type: object
                type: object
              reuse:
                default: true
                description: Reuse lets each renderer reuse what its last frame shows
                  where it still holds (default true).
                type: boolean
              sceneRef:
                description: SceneRef names a Scene in the same namespace.
                minLength: 1
                type: string
              stereo:
                default: true
                description: Stereo renders one image per eye (default); false renders
                  one, for a desktop viewer.
                type: boolean
            required:
            - sceneRef
            type: object
          status:
            description: Status is the session as it runs.
            properties:
              clients:
                description: Clients watching, as the encoder last said.
                format: int32
                type: integer
              conditions:
                description: |-
                  Conditions: SceneReady, EncoderReady, RenderersReady, Reachable, Ready and, with autoscale,
                  ScalingLimited.
                items:
                  description: Condition contains details for one aspect of the current
                    state of this API Resource.
                  properties:
                    lastTransitionTime:
                      description: |-
                        lastTransitionTime is the last time the condition transitioned from one status to another.
                        This should be when the underlying condition changed.  If that is not known, then using the time when the API field changed is acceptable.
                      format: date-time
                      type: string
                    message:
                      description: |-
                        message is a human readable message indicating details about the transition.
                        This may be an empty string.
                      maxLength: 32768
                      type: string
                    observedGeneration:
                      description: |-
                        observedGeneration represents the .metadata.generation that the condition was set based upon.
                        For instance, if .metadata.generation is currently 12, but the .status.conditions[x].observedGeneration is 9, the condition is out of date
                        with respect to the current state of the instance.
                      format: int64
                      minimum: 0
                      type: integer
                    reason:
                      description: |-
                        reason contains a programmatic identifier indicating the reason for the condition's last transition.
                        Producers of specific condition types may define expected values and meanings for this field,
                        and whether the values are considered a guaranteed API.
                        The value should be a CamelCase string.
                        This field may not be empty.
                      maxLength: 1024
                      minLength: 1
                      pattern: ^[A-Za-z]([A-Za-z0-9_,:]*[A-Za-z0-9_])?$
                      type: string
                    status:
                      description: status of the condition, one of True, False, Unknown.
                      enum:
                      - "True"
                      - "False"
                      - Unknown
                      type: string
                    type:
                      description: type of condition in CamelCase or in foo.example.com/CamelCase.
                      maxLength: 316
                      pattern: ^([a-z0-9]([-a-z0-9]*[a-z0-9])?(\.[a-z0-9]([-a-z0-9]*[a-z0-9])?)*/)?(([A-Za-z0-9][-A-Za-z0-9_.]*)?[A-Za-z0-9])$
                      type: string
                  required:
                  - lastTransitionTime
                  - message
                  - reason
                  - status
                  - type
                  type: object
                type: array
                x-kubernetes-list-map-keys:
                - type
                x-kubernetes-list-type: map
              deliveredFPS:
                description: DeliveredFPS is the frame rate the encoder last sent
                  to its clients.
                type: number
              fewerSince:
                description: |-
                  FewerSince is since when fewer renderers would hold the target (the autoscaler gives one back once
                  that has lasted 30 s).
                format: date-time
                type: string
              frameWorkMs:
                description: |-
                  FrameWorkMs is the renderers' time per frame, summed over its parts (eyes, tiles), as the encoder last
                  measured it: with N renderers the stream holds at most N * 1000 / frameWorkMs fps.
                type: number
              lastActive:
                description: LastActive is when a client was last seen watching.
                format: date-time
                type: string
              lastScaled:
                description: LastScaled is when the autoscaler last changed the number
                  of renderers.
                format: date-time
                type: string
              observedGeneration:
                description: ObservedGeneration is the spec generation this status
                  describes.
                format: int64
                type: integer
              phase:
                description: 'Phase: WaitingForScene, Starting, Ready (streaming),
                  Idle (renderers scaled to zero) or Ended.'
                type: string
              readyRenderers:
                description: ReadyRenderers is how many renderer pods are Ready.
                format: int32
                type: integer
              renderers:
                description: |-
                  Renderers is how many renderer pods the session wants now: spec.renderers, the autoscaler's choice,
                  or 0 while idle.
                format: int32
                type: integer
              tokenSecret:
                description: TokenSecret names the Secret holding the session's tokens
                  and its url.
                type: string
              url:
                description: |-
                  URL of the session page: the Ingress's https host, else http://localhost:8080/ as `kubectl port-forward`
                  serves it (the Reachable condition gives the command). The token that opens it is in the Secret named by
                  tokenSecret (its key "url" has both).
                type: string
            type: object
        required:
        - spec
        type: object
    served: true
    storage: true
    subresources:
      scale:
        specReplicasPath: .spec.renderers
        statusReplicasPath: .status.readyRenderers
      status: {}

---
# Source: instantxr/templates/rbac.yaml
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRole
metadata:
  name: xr-instantxr-operator
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
rules:
  - apiGroups:
    - ""
    resources:
    - configmaps
    verbs:
    - create
    - patch
  - apiGroups:
    - ""
    resources:
    - persistentvolumeclaims
    - secrets
    verbs:
    - create
    - get
    - list
    - patch
    - watch
  - apiGroups:
    - ""
    resources:
    - pods
    verbs:
    - delete
    - get
    - list
    - patch
    - watch
  - apiGroups:
    - ""
    resources:
    - services
    verbs:
    - create
    - delete
    - get
    - list
    - patch
    - watch
  - apiGroups:
    - apps
    resources:
    - deployments
    - replicasets
    verbs:
    - create
    - delete
    - get
    - list
    - patch
    - watch
  - apiGroups:
    - batch
    resources:
    - jobs
    verbs:
    - create
    - delete
    - get
    - list
    - patch
    - watch
  - apiGroups:
    - events.k8s.io
    resources:
    - events
    verbs:
    - create
    - patch
  - apiGroups:
    - instantxr.dev
    resources:
    - scenes
    - xrsessions
    verbs:
    - get
    - list
    - watch
  - apiGroups:
    - instantxr.dev
    resources:
    - scenes/status
    - xrsessions/status
    verbs:
    - get
    - patch
    - update
  - apiGroups:
    - networking.k8s.io
    resources:
    - ingresses
    verbs:
    - create
    - delete
    - get
    - list
    - patch
    - watch
  - apiGroups:
    - networking.k8s.io
    resources:
    - networkpolicies
    verbs:
    - create
    - get
    - list
    - patch
    - watch

---
# Source: instantxr/templates/rbac.yaml
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRoleBinding
metadata:
  name: xr-instantxr-operator
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: ClusterRole
  name: xr-instantxr-operator
subjects:
  - kind: ServiceAccount
    name: xr-instantxr-operator
    namespace: instantxr-system

---
# Source: instantxr/templates/rbac.yaml
# Leader election: a Lease in the release's namespace only.
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: xr-instantxr-operator-leader-election
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
rules:
  - apiGroups: [coordination.k8s.io]
    resources: [leases]
    verbs: [get, list, watch, create, update, patch, delete]
  - apiGroups: [events.k8s.io]
    resources: [events]
    verbs: [create, patch]

---
# Source: instantxr/templates/rbac.yaml
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: xr-instantxr-operator-leader-election
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: xr-instantxr-operator-leader-election
subjects:
  - kind: ServiceAccount
    name: xr-instantxr-operator
    namespace: instantxr-system

---
# Source: instantxr/templates/service.yaml
apiVersion: v1
kind: Service
metadata:
  name: xr-instantxr-operator-metrics
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
spec:
  selector:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
  ports:
    - {name: metrics, port: 8080, targetPort: metrics}

---
# Source: instantxr/templates/deployment.yaml
apiVersion: apps/v1
kind: Deployment
metadata:
  name: xr-instantxr-operator
  namespace: instantxr-system
  labels:
    app.kubernetes.io/name: instantxr
    app.kubernetes.io/instance: xr
    app.kubernetes.io/component: operator
    app.kubernetes.io/version: "0.1.0"
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: instantxr-0.1.0
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: instantxr
      app.kubernetes.io/instance: xr
      app.kubernetes.io/component: operator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: instantxr
        app.kubernetes.io/instance: xr
        app.kubernetes.io/component: operator
        app.kubernetes.io/version: "0.1.0"
        app.kubernetes.io/managed-by: Helm
        helm.sh/chart: instantxr-0.1.0
      annotations:
        # a values change restarts the operator with its new configuration
        checksum/config: 70617ee1f3d73dfeef6c3b4149bf4b9f2b86b325c4ad6f8e2c9d7805432e1874
    spec:
      serviceAccountName: xr-instantxr-operator
      securityContext:
        runAsGroup: 65532
        runAsNonRoot: true
        runAsUser: 65532
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: operator
          image: "instantxr/operator:0.1.0"
          imagePullPolicy: IfNotPresent
          args:
            - --config=/etc/instantxr/config.yaml
            - --leader-elect=true
            - --metrics-bind-address=:8080
            - --health-probe-bind-address=:8081
          ports:
            - {name: metrics, containerPort: 8080}
            - {name: probes, containerPort: 8081}
          livenessProbe:
            httpGet: {path: /healthz, port: probes}
            periodSeconds: 20
          readinessProbe:
            httpGet: {path: /readyz, port: probes}
            periodSeconds: 10
          resources:
            limits:
              memory: 256Mi
            requests:
              cpu: 50m
              memory: 64Mi
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop:
              - ALL
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: config, mountPath: /etc/instantxr, readOnly: true}
      volumes:
        - name: config
          configMap:
            name: xr-instantxr-operator
