// The InstantXR operator: reconciles Scenes into Jobs and XRSessions into Deployments.
package main

import (
	"flag"
	"fmt"
	"os"
	"strings"

	"k8s.io/apimachinery/pkg/runtime"
	utilruntime "k8s.io/apimachinery/pkg/util/runtime"
	clientgoscheme "k8s.io/client-go/kubernetes/scheme"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/healthz"
	"sigs.k8s.io/controller-runtime/pkg/log/zap"
	metricsserver "sigs.k8s.io/controller-runtime/pkg/metrics/server"
	"sigs.k8s.io/yaml"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/controller"
	"instantxr.dev/operator/internal/objects"
)

func main() {
	var configPath, metricsAddr, probeAddr string
	var leaderElect, checkConfig bool
	flag.StringVar(&configPath, "config", "", "operator configuration (images, renderer resources, scheduling): YAML")
	flag.StringVar(&metricsAddr, "metrics-bind-address", ":8080", "address of the Prometheus metrics endpoint (0 turns it off)")
	flag.StringVar(&probeAddr, "health-probe-bind-address", ":8081", "address of /healthz and /readyz")
	flag.BoolVar(&leaderElect, "leader-elect", false, "elect a leader, so that only one replica reconciles")
	flag.BoolVar(&checkConfig, "check-config", false, "read the configuration, print it as the operator sees it, exit")
	opts := zap.Options{}
	opts.BindFlags(flag.CommandLine)
	flag.Parse()
	ctrl.SetLogger(zap.New(zap.UseFlagOptions(&opts)))
	log := ctrl.Log.WithName("setup")

	cfg := objects.Config{}
	if configPath != "" {
		b, err := os.ReadFile(configPath)
		if err == nil {
			err = yaml.UnmarshalStrict(b, &cfg)
		}
		if err == nil {
			err = cfg.Validate()
		}
		if err != nil {
			log.Error(err, "reading the configuration", "path", configPath)
			os.Exit(2)
		}
	}
	cfg = cfg.Defaults()
	if cfg.OperatorNamespace == "" {
		cfg.OperatorNamespace = podNamespace()
	}
	if checkConfig {
		b, _ := yaml.Marshal(cfg)
		fmt.Print(string(b))
		return
	}

	scheme := runtime.NewScheme()
	utilruntime.Must(clientgoscheme.AddToScheme(scheme))
	utilruntime.Must(v1.AddToScheme(scheme))
	mgr, err := ctrl.NewManager(ctrl.GetConfigOrDie(), ctrl.Options{
		Scheme:                 scheme,
		Metrics:                metricsserver.Options{BindAddress: metricsAddr},
		HealthProbeBindAddress: probeAddr,
		LeaderElection:         leaderElect,
		LeaderElectionID:       "instantxr-operator.instantxr.dev",
		Cache:                  controller.CacheOptions(),
	})
	if err != nil {
		log.Error(err, "starting the manager")
		os.Exit(1)
	}
	rec := mgr.GetEventRecorder("instantxr-operator")
	if err := (&controller.SceneReconciler{Client: mgr.GetClient(), Scheme: scheme, Recorder: rec,
		Config: cfg, Progress: controller.HTTPProgress{}}).SetupWithManager(mgr); err != nil {
		log.Error(err, "scene controller")
		os.Exit(1)
	}
	if err := (&controller.XRSessionReconciler{Client: mgr.GetClient(), Scheme: scheme, Recorder: rec, Config: cfg,
		Probe: controller.HTTPProbe{}, Assigner: controller.HTTPAssigner{}}).SetupWithManager(mgr); err != nil {
		log.Error(err, "xrsession controller")
		os.Exit(1)
	}
	utilruntime.Must(mgr.AddHealthzCheck("healthz", healthz.Ping))
	utilruntime.Must(mgr.AddReadyzCheck("readyz", healthz.Ping))
	log.Info("starting", "rendererImage", cfg.RendererImage, "encoderImage", cfg.EncoderImage)
	if err := mgr.Start(ctrl.SetupSignalHandler()); err != nil {
		log.Error(err, "manager stopped")
		os.Exit(1)
	}
}

// podNamespace is the namespace the operator's pod runs in ("" outside a cluster).
func podNamespace() string {
	if ns := os.Getenv("POD_NAMESPACE"); ns != "" {
		return ns
	}
	b, err := os.ReadFile("/var/run/secrets/kubernetes.io/serviceaccount/namespace")
	if err != nil {
		return ""
	}
	return strings.TrimSpace(string(b))
}
