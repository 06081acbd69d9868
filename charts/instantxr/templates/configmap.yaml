# What the operator puts in the pods it makes (read by the operator at start: --config).
apiVersion: v1
kind: ConfigMap
metadata:
  name: {{ include "instantxr.operator" . }}
  namespace: {{ .Release.Namespace }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
data:
  config.yaml: |
    rendererImage: {{ include "instantxr.image" (dict "image" .Values.workloadImages.renderer "root" .) | quote }}
    encoderImage: {{ include "instantxr.image" (dict "image" .Values.workloadImages.encoder "root" .) | quote }}
    imagePullPolicy: {{ .Values.workloadImages.pullPolicy }}
    rendererDevice: {{ .Values.renderer.device }}
    # Each kind of pod in full: encoders and Jobs place as renderers do unless they say otherwise.
    workloads:
      encoder:
        resources:
          {{- toYaml .Values.encoder.resources | nindent 10 }}
        nodeSelector:
          {{- toYaml (.Values.encoder.nodeSelector | default .Values.renderer.nodeSelector) | nindent 10 }}
        tolerations:
          {{- toYaml (.Values.encoder.tolerations | default .Values.renderer.tolerations) | nindent 10 }}
      renderer:
        resources:
          {{- toYaml .Values.renderer.resources | nindent 10 }}
        nodeSelector:
          {{- toYaml .Values.renderer.nodeSelector | nindent 10 }}
        tolerations:
          {{- toYaml .Values.renderer.tolerations | nindent 10 }}
      jobs:
        resources:
          {{- toYaml .Values.jobs.resources | nindent 10 }}
        nodeSelector:
          {{- toYaml (.Values.jobs.nodeSelector | default .Values.renderer.nodeSelector) | nindent 10 }}
        tolerations:
          {{- toYaml (.Values.jobs.tolerations | default .Values.renderer.tolerations) | nindent 10 }}
    {{- with .Values.workloadPods }}
    imagePullSecrets:
      {{- toYaml .imagePullSecrets | nindent 6 }}
    podAnnotations:
      {{- toYaml .annotations | nindent 6 }}
    podLabels:
      {{- toYaml .labels | nindent 6 }}
    {{- /* only when given: the operator keeps its restrictive defaults otherwise */}}
    {{- with .podSecurityContext }}
    podSecurityContext:
      {{- toYaml . | nindent 6 }}
    {{- end }}
    {{- with .securityContext }}
    securityContext:
      {{- toYaml . | nindent 6 }}
    {{- end }}
    {{- end }}
    ingressClassName: {{ .Values.ingress.className | quote }}
    ingressDomain: {{ .Values.ingress.domain | quote }}
    storageClassName: {{ .Values.storageClassName | quote }}
    networkPolicies: {{ .Values.networkPolicies.enabled }}
    fetchAllowPrivateNetworks: {{ .Values.fetch.allowPrivateNetworks }}
