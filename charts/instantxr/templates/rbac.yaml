{{- /* The rules are generated from the reconcilers' +kubebuilder:rbac markers (make operator-generate). */ -}}
{{- $role := .Files.Get "files/rbac/role.yaml" | fromYaml }}
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRole
metadata:
  name: {{ include "instantxr.operator" . }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
rules:
  {{- toYaml $role.rules | nindent 2 }}
---
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRoleBinding
metadata:
  name: {{ include "instantxr.operator" . }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: ClusterRole
  name: {{ include "instantxr.operator" . }}
subjects:
  - kind: ServiceAccount
    name: {{ include "instantxr.operator" . }}
    namespace: {{ .Release.Namespace }}
{{- if .Values.leaderElection }}
---
# Leader election: a Lease in the release's namespace only.
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: {{ include "instantxr.operator" . }}-leader-election
  namespace: {{ .Release.Namespace }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
rules:
  - apiGroups: [coordination.k8s.io]
    resources: [leases]
    verbs: [get, list, watch, create, update, patch, delete]
  - apiGroups: [events.k8s.io]
    resources: [events]
    verbs: [create, patch]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: {{ include "instantxr.operator" . }}-leader-election
  namespace: {{ .Release.Namespace }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: {{ include "instantxr.operator" . }}-leader-election
subjects:
  - kind: ServiceAccount
    name: {{ include "instantxr.operator" . }}
    namespace: {{ .Release.Namespace }}
{{- end }}
