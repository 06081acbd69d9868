apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ include "instantxr.operator" . }}
  namespace: {{ .Release.Namespace }}
  labels:
    {{- include "instantxr.labels" . | nindent 4 }}
spec:
  replicas: {{ .Values.replicaCount }}
  selector:
    matchLabels:
      {{- include "instantxr.selectorLabels" . | nindent 6 }}
  template:
    metadata:
      labels:
        {{- include "instantxr.labels" . | nindent 8 }}
        {{- /* podLabels never replace the chart's own (the Deployment's selector is among them) */}}
        {{- $own := include "instantxr.labels" . | fromYaml }}
        {{- range $k, $v := .Values.podLabels }}
        {{- if not (hasKey $own $k) }}
        {{ $k }}: {{ $v | quote }}
        {{- end }}
        {{- end }}
      annotations:
        # a values change restarts the operator with its new configuration
        checksum/config: {{ include (print $.Template.BasePath "/configmap.yaml") . | sha256sum }}
        {{- with omit .Values.podAnnotations "checksum/config" }}
        {{- toYaml . | nindent 8 }}
        {{- end }}
    spec:
      serviceAccountName: {{ include "instantxr.operator" . }}
      {{- with .Values.imagePullSecrets }}
      imagePullSecrets:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.podSecurityContext }}
      securityContext:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      containers:
        - name: operator
          image: {{ include "instantxr.image" (dict "image" .Values.image "root" .) | quote }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          args:
            - --config=/etc/instantxr/config.yaml
            - --leader-elect={{ .Values.leaderElection }}
            - --metrics-bind-address={{ if .Values.metrics.enabled }}:{{ .Values.metrics.port }}{{ else }}0{{ end }}
            - --health-probe-bind-address=:8081
          ports:
            {{- if .Values.metrics.enabled }}
            - {name: metrics, containerPort: {{ .Values.metrics.port }}}
            {{- end }}
            - {name: probes, containerPort: 8081}
          livenessProbe:
            httpGet: {path: /healthz, port: probes}
            periodSeconds: 20
          readinessProbe:
            httpGet: {path: /readyz, port: probes}
            periodSeconds: 10
          resources:
            {{- toYaml .Values.resources | nindent 12 }}
          {{- with .Values.securityContext }}
          securityContext:
            {{- toYaml . | nindent 12 }}
          {{- end }}
          volumeMounts:
            - {name: config, mountPath: /etc/instantxr, readOnly: true}
      volumes:
        - name: config
          configMap:
            name: {{ include "instantxr.operator" . }}
      {{- with .Values.nodeSelector }}
      nodeSelector:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.tolerations }}
      tolerations:
        {{- toYaml . | nindent 8 }}
      {{- end }}
      {{- with .Values.affinity }}
      affinity:
        {{- toYaml . | nindent 8 }}
      {{- end }}
