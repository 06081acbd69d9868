package controller

import (
	"github.com/prometheus/client_golang/prometheus"
	"sigs.k8s.io/controller-runtime/pkg/metrics"
)

// What the operator adds to controller-runtime's own metrics (reconcile counts and latencies, work queues),
// on the manager's /metrics endpoint.
var (
	stageJobs = prometheus.NewCounterVec(prometheus.CounterOpts{
		Name: "instantxr_scene_stage_jobs_total",
		Help: "Scene stage Jobs by stage and how they ended (started, succeeded, failed).",
	}, []string{"stage", "result"})
	sessionRenderers = prometheus.NewGaugeVec(prometheus.GaugeOpts{
		Name: "instantxr_session_renderers",
		Help: "Renderer pods of a session: wanted now (0 while idle) and ready.",
	}, []string{"namespace", "session", "state"})
	sessionClients = prometheus.NewGaugeVec(prometheus.GaugeOpts{
		Name: "instantxr_session_clients",
		Help: "Clients watching a session, as its encoder last said.",
	}, []string{"namespace", "session"})
)

func init() {
	metrics.Registry.MustRegister(stageJobs, sessionRenderers, sessionClients)
}
