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
