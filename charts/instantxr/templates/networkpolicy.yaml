{{- if .Values.networkPolicies.enabled }}
# The operator takes traffic only on its metrics and probe ports; each session's own policies are made by the
# operator beside the session (renderers reachable only from their encoder).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: {{ include "instantxr.operator" . }}
  namespace: {{ .Release.Namespace }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
spec:
  podSelector:
    matchLabels:
      {{- include "instantxr.selectorLabels" . | nindent 6 }}
  policyTypes: [Ingress]
  ingress:
    - ports:
        - {port: 8081}
        {{- if .Values.metrics.enabled }}
        - {port: {{ .Values.metrics.port }}}
        {{- end }}
{{- end }}
