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
    encoderResources:
      {{- toYaml .Values.encoder.resources | nindent 6 }}
    rendererResources:
      {{- toYaml .Values.renderer.resources | nindent 6 }}
    nodeSelector:
      {{- toYaml .Values.renderer.nodeSelector | nindent 6 }}
    tolerations:
      {{- toYaml .Values.renderer.tolerations | nindent 6 }}
    ingressClassName: {{ .Values.ingress.className | quote }}
    ingressDomain: {{ .Values.ingress.domain | quote }}
    storageClassName: {{ .Values.storageClassName | quote }}
    networkPolicies: {{ .Values.networkPolicies.enabled }}
    fetchAllowPrivateNetworks: {{ .Values.fetch.allowPrivateNetworks }}
