package controller

// The reconcilers against a real kube-apiserver and etcd (envtest; binaries built on this machine, found
// through KUBEBUILDER_ASSETS), plus a real kube-controller-manager running only its garbage collector (and pvc-protection), so
// owner references are checked by deleting things. No kubelet: pods never run here, so Job and Deployment
// progress is written into their status by the tests, as the Job and Deployment controllers would.

import (
	"context"
	"encoding/json"
	"fmt"
	"os"
	"os/exec"
	"path/filepath"
	"sync"
	"testing"
	"time"

	"go.uber.org/zap/zapcore"
	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/runtime"
	utilruntime "k8s.io/apimachinery/pkg/util/runtime"
	clientgoscheme "k8s.io/client-go/kubernetes/scheme"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/envtest"
	"sigs.k8s.io/controller-runtime/pkg/log/zap"
	metricsserver "sigs.k8s.io/controller-runtime/pkg/metrics/server"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

var (
	k8s      client.Client // as a user would talk to the API server
	operator client.Client // as the operator's reconcilers do: through its cache
	scheme   = runtime.NewScheme()
	probe    = &localProbe{asked: map[string]int{}}
	progress = &fakeProgress{said: map[string]Progress{}}
	assigner = &fakeAssigner{}
	clock    = &testClock{}
	noAssets bool // KUBEBUILDER_ASSETS unset: every test here says it is skipped, none passes silently
)

func needEnvtest(t *testing.T) {
	t.Helper()
	if noAssets {
		t.Skip("KUBEBUILDER_ASSETS is not set: no API server to test against (make operator-test builds one)")
	}
}

// localProbe points the session controller at encoders the tests run on loopback, and counts how often
// each session was asked (a test waits for reconcile passes, not for time to go by).
type localProbe struct {
	url   string
	mu    sync.Mutex
	asked map[string]int
}

func (p *localProbe) Activity(ctx context.Context, x *v1.XRSession) (Activity, error) {
	p.mu.Lock()
	p.asked[x.Namespace+"/"+x.Name]++
	p.mu.Unlock()
	if p.url == "" {
		return Activity{}, fmt.Errorf("no encoder for %s", x.Name)
	}
	return HTTPProbe{BaseURL: func(*v1.XRSession) string { return p.url }}.Activity(ctx, x)
}

// times is how often the session has been asked who is watching.
func (p *localProbe) times(ns, name string) int {
	p.mu.Lock()
	defer p.mu.Unlock()
	return p.asked[ns+"/"+name]
}

// fakeProgress is what train pods say of their progress, by pod name (no kubelet runs them here).
type fakeProgress struct {
	mu   sync.Mutex
	said map[string]Progress
}

func (f *fakeProgress) Progress(_ context.Context, pod *corev1.Pod) (Progress, error) {
	f.mu.Lock()
	defer f.mu.Unlock()
	p, ok := f.said[pod.Namespace+"/"+pod.Name]
	if !ok {
		return Progress{}, fmt.Errorf("pod %s serves no progress", pod.Name)
	}
	return p, nil
}

func (f *fakeProgress) set(ns, pod string, p Progress) {
	f.mu.Lock()
	defer f.mu.Unlock()
	f.said[ns+"/"+pod] = p
}

// fakeAssigner records the assignments warm renderers were given (no kubelet runs them here); a pod named
// (NAMESPACE/NAME) in fail refuses its assignment.
type fakeAssigner struct {
	mu   sync.Mutex
	got  []assigned
	fail map[string]bool
}

type assigned struct {
	pod, poolToken string
	a              Assignment
}

func (f *fakeAssigner) Assign(_ context.Context, pod *corev1.Pod, poolToken string, a Assignment) error {
	f.mu.Lock()
	defer f.mu.Unlock()
	if f.fail[pod.Namespace+"/"+pod.Name] {
		return fmt.Errorf("connection refused")
	}
	f.got = append(f.got, assigned{pod.Namespace + "/" + pod.Name, poolToken, a})
	return nil
}

func (f *fakeAssigner) of(ns, pod string) []assigned {
	f.mu.Lock()
	defer f.mu.Unlock()
	var out []assigned
	for _, g := range f.got {
		if g.pod == ns+"/"+pod {
			out = append(out, g)
		}
	}
	return out
}

// testClock is the session controller's clock: real time plus what the tests skip ahead (an idle timeout
// passes when a test says so, not after a wall-clock wait).
type testClock struct {
	mu     sync.Mutex
	offset time.Duration
}

func (c *testClock) Now() time.Time {
	c.mu.Lock()
	defer c.mu.Unlock()
	return time.Now().Add(c.offset)
}

func (c *testClock) Advance(d time.Duration) {
	c.mu.Lock()
	defer c.mu.Unlock()
	c.offset += d
}

func TestMain(m *testing.M) {
	if os.Getenv("KUBEBUILDER_ASSETS") == "" {
		noAssets = true
		os.Exit(m.Run())
	}
	ctrl.SetLogger(zap.New(zap.UseDevMode(true), zap.Level(zapcore.Level(zapLevel()))))
	utilruntime.Must(clientgoscheme.AddToScheme(scheme))
	utilruntime.Must(v1.AddToScheme(scheme))
	env := &envtest.Environment{
		CRDDirectoryPaths:     []string{filepath.Join("..", "..", "..", "charts", "instantxr", "files", "crds")},
		ErrorIfCRDPathMissing: true,
	}
	env.ControlPlane.GetAPIServer().Configure().Set("endpoint-reconciler-type", "none")
	cfg, err := env.Start()
	if err != nil {
		fmt.Println("envtest:", err)
		os.Exit(1)
	}
	gc, err := startGarbageCollector(env.KubeConfig)
	if err != nil {
		fmt.Println("kube-controller-manager:", err)
		_ = env.Stop()
		os.Exit(1)
	}
	k8s, err = client.New(cfg, client.Options{Scheme: scheme})
	utilruntime.Must(err)

	mgr, err := ctrl.NewManager(cfg, ctrl.Options{Scheme: scheme, Metrics: metricsserver.Options{BindAddress: "0"},
		Cache: CacheOptions()})
	utilruntime.Must(err)
	operator = mgr.GetClient()
	rec := mgr.GetEventRecorder("instantxr-operator")
	conf := objects.Config{NetworkPolicies: true, OperatorNamespace: "instantxr-system"}.Defaults()
	utilruntime.Must((&SceneReconciler{Client: mgr.GetClient(), Scheme: scheme, Recorder: rec, Config: conf,
		Progress: progress, ProgressEvery: 300 * time.Millisecond}).SetupWithManager(mgr))
	utilruntime.Must((&XRSessionReconciler{Client: mgr.GetClient(), Scheme: scheme, Recorder: rec, Config: conf,
		Probe: probe, Assigner: assigner, Now: clock.Now, PollInterval: 200 * time.Millisecond}).SetupWithManager(mgr))
	ctx, cancel := context.WithCancel(context.Background())
	go func() { utilruntime.Must(mgr.Start(ctx)) }()

	code := m.Run()
	cancel()
	_ = gc.Process.Kill()
	_ = gc.Wait()
	_ = env.Stop()
	os.Exit(code)
}

func zapLevel() int8 {
	if os.Getenv("OPERATOR_TEST_VERBOSE") != "" {
		return -1
	}
	return 1 // errors only
}

// startGarbageCollector runs kube-controller-manager with only its garbage collector (and the controller that
// lets a deleted volume claim go) against envtest.
func startGarbageCollector(kubeconfig []byte) (*exec.Cmd, error) {
	dir, err := os.MkdirTemp("", "kcm")
	if err != nil {
		return nil, err
	}
	kc := filepath.Join(dir, "kubeconfig")
	if err := os.WriteFile(kc, kubeconfig, 0o600); err != nil {
		return nil, err
	}
	bin := filepath.Join(os.Getenv("KUBEBUILDER_ASSETS"), "kube-controller-manager")
	cmd := exec.Command(bin, "--kubeconfig", kc, "--controllers", "garbagecollector,pvc-protection", "--leader-elect=false",
		"--secure-port", "0", "--use-service-account-credentials=false")
	log, _ := os.Create(filepath.Join(dir, "kcm.log"))
	cmd.Stdout, cmd.Stderr = log, log
	return cmd, cmd.Start()
}

// eventually retries check until it returns nil or the timeout passes.
func eventually(t *testing.T, timeout time.Duration, what string, check func() error) {
	t.Helper()
	deadline := time.Now().Add(timeout)
	var err error
	for time.Now().Before(deadline) {
		if err = check(); err == nil {
			return
		}
		time.Sleep(50 * time.Millisecond)
	}
	t.Fatalf("%s: %v", what, err)
}

var nsCount int

// namespace makes a fresh namespace for one test.
func namespace(t *testing.T) string {
	t.Helper()
	nsCount++
	ns := fmt.Sprintf("t%d-%d", nsCount, time.Now().UnixNano()%100000)
	obj := &corev1.Namespace{}
	obj.Name = ns
	if err := k8s.Create(context.Background(), obj); err != nil {
		t.Fatal(err)
	}
	return ns
}

// get reads an object by namespace and name.
func get[T client.Object](t *testing.T, obj T, ns, name string) T {
	t.Helper()
	if err := k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: name}, obj); err != nil {
		t.Fatal(err)
	}
	return obj
}

// waitFor re-reads an object until ok says yes; the failure shows its last status.
func waitFor[T client.Object](t *testing.T, fresh func() T, ns, name, what string, ok func(T) bool) T {
	t.Helper()
	var obj T
	eventually(t, 15*time.Second, what, func() error {
		obj = get(t, fresh(), ns, name)
		if !ok(obj) {
			b, _ := json.Marshal(obj)
			return fmt.Errorf("%s", b)
		}
		return nil
	})
	return obj
}
