apiVersion: v1
kind: ServiceAccount
metadata:
  name: {{ include "instantxr.operator" . }}
  namespace: {{ .Release.Namespace }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
