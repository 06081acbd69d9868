{{- /*
The CRDs, from files/crds (controller-gen writes them there: make operator-generate). Templates rather than a
crds/ folder, which Helm installs once and never upgrades: here `helm upgrade` upgrades them, and with
crds.keep `helm uninstall` leaves them, and with them every Scene and XRSession.
*/ -}}
{{- if .Values.crds.install }}
{{- range $path, $_ := .Files.Glob "files/crds/*.yaml" }}
{{- $crd := $.Files.Get $path | fromYaml }}
{{- $meta := $crd.metadata }}
{{- $_ := set $meta "labels" (merge (include "instantxr.labels" $ | fromYaml) (default dict $meta.labels)) }}
{{- if $.Values.crds.keep }}
{{- $_ := set $meta "annotations" (merge (dict "helm.sh/resource-policy" "keep") (default dict $meta.annotations)) }}
{{- end }}
---
{{ toYaml $crd }}
{{- end }}
{{- end }}
