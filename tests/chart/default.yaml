---
# Source: instantxr/crds/instantxr.dev_scenes.yaml
---
apiVersion: apiextensions.k8s.io/v1
kind: CustomResourceDefinition
metadata:
  annotations:
    controller-gen.kubebuilder.io/version: v0.23.0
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
            description: SceneSpec is what to build.
            properties:
              alignment:
                description: |-
                  Alignment corrects where the scene stands in the headset's world (XR "local-floor" metres, floor at y = 0).
                  It is applied to the trained artifact's scene.json: structure from motion and training do not rerun, and
                  assets, placed in metres, keep their real size. Without it the scene stands as reconstruct found it.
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
                      description: Transform places an asset in XR "local-floor" metres.
                      properties:
                        rotation:
                          description: Rotation quaternion x, y, z, w.
                          items:
                            type: number
                          maxItems: 4
                          minItems: 4
                          type: array
                        scale:
                          exclusiveMinimum: true
                          minimum: 0
                          type: number
                        translation:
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
                description: 'PhotoSource is where the photos come from: an archive
                  to download or a folder on a volume, never both.'
                properties:
                  hasPoses:
                    description: 'HasPoses says the photo set carries its camera poses
                      (transforms.json): structure from motion is skipped.'
                    type: boolean
                  pvc:
                    description: PVC holding the photo folder already.
                    properties:
                      claimName:
                        minLength: 1
                        type: string
                      path:
                        description: Path inside the volume.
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
                description: Resources of the reconstruct and train containers; GPUs
                  as nvidia.com/gpu limits.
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
                description: StorageSpec is the volume the scene's artifacts (photos,
                  poses, weights) live on.
                properties:
                  accessMode:
                    default: ReadWriteOnce
                    description: ReadWriteOnce keeps renderers on one node; ReadWriteMany
                      lets them spread.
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
                    pattern: ^(\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))(([KMGTPE]i)|[numkMGTPE]|([eE](\+|-)?(([0-9]+(\.[0-9]*)?)|(\.[0-9]+))))?$
                    x-kubernetes-int-or-string: true
                  storageClassName:
                    type: string
                type: object
              training:
                default:
                  duration: 10m
                description: TrainingBudget bounds training; it stops at whichever
                  limit comes first.
                properties:
                  duration:
                    description: Wall-clock budget, e.g. "10m".
                    type: string
                    x-kubernetes-validations:
                    - message: duration must be positive
                      rule: duration(self) > duration('0s')
                  steps:
                    format: int64
                    maximum: 10000000
                    minimum: 1
                    type: integer
                  targetPSNR:
                    description: Stop once held-out PSNR reaches this (dB).
                    maximum: 80
                    minimum: 1
                    type: number
                type: object
                x-kubernetes-validations:
                - message: give at least one of steps, duration or targetPSNR
                  rule: has(self.steps) || has(self.duration) || has(self.targetPSNR)
            required:
            - photos
            type: object
          status:
            description: SceneStatus is what has been built.
            properties:
              artifact:
                description: 'Artifact is where the trained scene is: pvc://CLAIM/PATH.'
                type: string
              conditions:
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
              metrics:
                description: SceneMetrics are what training reported.
                properties:
                  psnr:
                    type: number
                  registeredImages:
                    format: int32
                    type: integer
                  steps:
                    format: int64
                    type: integer
                  trainingSeconds:
                    type: number
                type: object
              observedGeneration:
                format: int64
                type: integer
              phase:
                type: string
              stages:
                items:
                  description: |-
                    StageStatus records a stage's last run: the hash of its inputs names its output folder, so a stage whose
                    inputs did not change is never run again.
                  properties:
                    done:
                      type: boolean
                    inputHash:
                      type: string
                    job:
                      type: string
                    name:
                      type: string
                    skipped:
                      type: boolean
                  required:
                  - inputHash
                  - name
                  type: object
                type: array
                x-kubernetes-list-map-keys:
                - name
                x-kubernetes-list-type: map
            type: object
        required:
        - spec
        type: object
    served: true
    storage: true
    subresources:
      status: {}

---
# Source: instantxr/crds/instantxr.dev_xrsessions.yaml
---
apiVersion: apiextensions.k8s.io/v1
kind: CustomResourceDefinition
metadata:
  annotations:
    controller-gen.kubebuilder.io/version: v0.23.0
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
    - jsonPath: .spec.renderers
      name: Wanted
      type: integer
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
            description: XRSessionSpec is one live stream of a Scene.
            properties:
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
                description: IngressSpec exposes the session's encoder outside the
                  cluster (WebXR needs HTTPS beyond localhost).
                properties:
                  className:
                    type: string
                  host:
                    description: |-
                      Host of the session's page; empty: NAME-NAMESPACE under the operator's ingress domain (the chart's
                      ingress.domain), and without one the session waits with a condition saying so.
                    pattern: ^[a-z0-9]([-a-z0-9.]*[a-z0-9])?$
                    type: string
                  tlsSecretName:
                    description: Secret with the TLS certificate for the host.
                    type: string
                type: object
              mode:
                default: frames
                description: 'frames: whole frames alternate over renderers (throughput);
                  tiles: each frame is split (latency).'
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
                description: Renderers is the number of renderer pods; changing it
                  scales the session live.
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
                type: boolean
            required:
            - sceneRef
            type: object
          status:
            description: XRSessionStatus is the session as it runs.
            properties:
              clients:
                description: Clients watching, as the encoder last said.
                format: int32
                type: integer
              conditions:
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
              lastActive:
                format: date-time
                type: string
              observedGeneration:
                format: int64
                type: integer
              phase:
                type: string
              readyRenderers:
                format: int32
                type: integer
              tokenSecret:
                type: string
              url:
                description: URL of the session page; the token that opens it is in
                  the Secret named by tokenSecret (key "url" has both).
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
    encoderResources:
      limits:
        memory: 1Gi
      requests:
        cpu: 500m
        memory: 256Mi
    rendererResources:
      limits:
        nvidia.com/gpu: 1
    nodeSelector:
      {}
    tolerations:
      []
    ingressClassName: ""
    ingressDomain: ""
    storageClassName: ""
    networkPolicies: true
    fetchAllowPrivateNetworks: false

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
    - get
    - list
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
        checksum/config: c0f30612a5e30ae7a4ce1b2c76a911ee00f0d1f6050a159ceae9dd0f3b92e70a
    spec:
      serviceAccountName: xr-instantxr-operator
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
        seccompProfile: {type: RuntimeDefault}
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
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: config, mountPath: /etc/instantxr, readOnly: true}
      volumes:
        - name: config
          configMap:
            name: xr-instantxr-operator
