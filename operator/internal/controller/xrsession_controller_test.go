package controller

import (
	"context"
	"fmt"
	"net"
	"net/http"
	"os"
	"os/exec"
	"path/filepath"
	"strings"
	"testing"
	"time"

	"golang.org/x/net/websocket"
	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/types"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/metrics"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// readyScene makes a Scene and takes it through its stages.
func readyScene(t *testing.T, ns, name string) *v1.Scene {
	t.Helper()
	must(t, k8s.Create(context.Background(), newScene(ns, name)))
	for _, stage := range []string{"fetch", "reconstruct", "train"} {
		finishJob(t, stageJob(t, ns, name, stage), 0, `{"registered": 20, "steps": 2000, "val_psnr": 25}`)
	}
	return waitScene(t, ns, name, "Ready", func(s *v1.Scene) bool { return s.Status.Phase == v1.PhaseReady })
}

func newSession(ns, name, scene string, renderers int32) *v1.XRSession {
	return &v1.XRSession{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: name},
		Spec: v1.XRSessionSpec{SceneRef: scene, Renderers: renderers}}
}

func waitSession(t *testing.T, ns, name, what string, ok func(*v1.XRSession) bool) *v1.XRSession {
	t.Helper()
	return waitFor(t, func() *v1.XRSession { return &v1.XRSession{} }, ns, name, what, ok)
}

func deployment(t *testing.T, ns, name string) (*appsv1.Deployment, error) {
	var d appsv1.Deployment
	err := k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: name}, &d)
	return &d, err
}

// markReady does what the Deployment controller and kubelets would: all wanted replicas ready.
func markReady(t *testing.T, ns, name string) {
	t.Helper()
	eventually(t, 10*time.Second, "marking "+name+" ready", func() error {
		d, err := deployment(t, ns, name)
		if err != nil {
			return err
		}
		n := *d.Spec.Replicas
		d.Status = appsv1.DeploymentStatus{ObservedGeneration: d.Generation, Replicas: n, ReadyReplicas: n,
			AvailableReplicas: n, UpdatedReplicas: n}
		return k8s.Status().Update(context.Background(), d)
	})
}

func replicas(t *testing.T, ns, name string, want int32) {
	t.Helper()
	eventually(t, 15*time.Second, fmt.Sprintf("%s at %d replicas", name, want), func() error {
		d, err := deployment(t, ns, name)
		if err != nil {
			return err
		}
		if *d.Spec.Replicas != want {
			return fmt.Errorf("%d replicas", *d.Spec.Replicas)
		}
		return nil
	})
}

func TestASessionWaitsForItsSceneThenRunsScalesAndIsCleanedUp(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = ""
	must(t, k8s.Create(context.Background(), newSession(ns, "demo", "room", 2)))
	x := waitSession(t, ns, "demo", "waiting for the scene", func(x *v1.XRSession) bool {
		return x.Status.Phase == v1.PhaseWaitingForScene
	})
	if c := condition(x.Status.Conditions, v1.SceneReady); !strings.Contains(c.Message, `scene "room" does not exist`) {
		t.Errorf("SceneReady %+v", c)
	}
	if _, err := deployment(t, ns, "demo-encoder"); err == nil {
		t.Fatal("an encoder started before its scene was ready")
	}

	scene := readyScene(t, ns, "room")
	eventually(t, 15*time.Second, "the encoder and renderers", func() error {
		if _, err := deployment(t, ns, "demo-renderer"); err != nil {
			return err
		}
		_, err := deployment(t, ns, "demo-encoder")
		return err
	})
	enc, _ := deployment(t, ns, "demo-encoder")
	ec := enc.Spec.Template.Spec.Containers[0]
	args := strings.Join(ec.Args, " ")
	if !strings.Contains(args, "--eye-width 640 --fps 30 --mode frames") || strings.Contains(args, "token") {
		t.Errorf("encoder runs %q (tokens belong in its environment, not its arguments)", args)
	}
	if env := ec.Env; len(env) < 2 || env[0].Name != "INSTANTXR_TOKEN" || env[0].ValueFrom.SecretKeyRef.Name != "demo-token" ||
		env[1].Name != "INSTANTXR_RENDERER_TOKEN" {
		t.Errorf("encoder environment %v", env)
	}
	ren, _ := deployment(t, ns, "demo-renderer")
	rc := ren.Spec.Template.Spec.Containers[0]
	if *ren.Spec.Replicas != 2 || !strings.Contains(strings.Join(rc.Args, " "), "/data/"+filepath.Base(scene.Status.Artifact)) ||
		!strings.Contains(strings.Join(rc.Args, " "), "ws://demo-encoder:8080/renderers") {
		t.Errorf("renderers: %d replicas, %q", *ren.Spec.Replicas, rc.Args)
	}
	if v := ren.Spec.Template.Spec.Volumes[0].PersistentVolumeClaim; v == nil || v.ClaimName != "room-data" || !v.ReadOnly {
		t.Errorf("renderer volume %+v", ren.Spec.Template.Spec.Volumes[0])
	}
	var svc corev1.Service
	must(t, k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "demo-encoder"}, &svc))
	var sec corev1.Secret
	must(t, k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "demo-token"}, &sec))
	tok := string(sec.Data["token"])
	if len(tok) < 30 || string(sec.Data["url"]) != "http://localhost:8080/?token="+tok {
		t.Errorf("token secret %q / %q", tok, sec.Data["url"])
	}

	var nps networkingv1.NetworkPolicyList
	must(t, k8s.List(context.Background(), &nps, client.InNamespace(ns)))
	names := map[string]bool{}
	for _, np := range nps.Items {
		names[np.Name] = true
	}
	if len(nps.Items) != 3 || !names["demo-renderer"] || !names["demo-encoder"] || !names["room-jobs"] {
		t.Errorf("network policies %v, want the renderers', the encoder's and the scene jobs'", names)
	}

	markReady(t, ns, "demo-encoder")
	markReady(t, ns, "demo-renderer")
	x = waitSession(t, ns, "demo", "Ready", func(x *v1.XRSession) bool { return x.Status.Phase == v1.PhaseStreaming })
	if x.Status.ReadyRenderers != 2 || x.Status.URL != "http://localhost:8080/" || x.Status.TokenSecret != "demo-token" {
		t.Errorf("status %+v", x.Status)
	}
	if tok2 := string(sec.Data["token"]); tok2 != tok {
		t.Error("the token changed")
	}

	// Scale live: more renderers, through the spec (or kubectl scale, through the scale subresource).
	var encBefore appsv1.Deployment
	must(t, k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "demo-encoder"}, &encBefore))
	x.Spec.Renderers = 4
	must(t, k8s.Update(context.Background(), x))
	replicas(t, ns, "demo-renderer", 4)
	// The page's "N of 4": the count reaches the encoder through its mounted ConfigMap, and its pod is not
	// touched (an argument would have restarted it, ending the session for every viewer).
	eventually(t, 15*time.Second, "the renderer count in the shape ConfigMap", func() error {
		var cm corev1.ConfigMap
		if err := k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "demo-shape"}, &cm); err != nil {
			return err
		}
		if cm.Data["renderers-expected"] != "4" {
			return fmt.Errorf("renderers-expected %q", cm.Data["renderers-expected"])
		}
		return nil
	})
	var encAfter appsv1.Deployment
	must(t, k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "demo-encoder"}, &encAfter))
	if encAfter.Generation != encBefore.Generation {
		t.Errorf("scaling changed the encoder's Deployment (generation %d -> %d): its pod restarts", encBefore.Generation,
			encAfter.Generation)
	}
	waitSession(t, ns, "demo", "Starting while the new renderers come up", func(x *v1.XRSession) bool {
		return x.Status.Phase == v1.PhaseStarting && x.Status.ObservedGeneration == x.Generation
	})
	markReady(t, ns, "demo-renderer")
	waitSession(t, ns, "demo", "4 renderers ready", func(x *v1.XRSession) bool {
		return x.Status.ReadyRenderers == 4 && x.Status.Phase == v1.PhaseStreaming
	})
	expectEvents(t, ns, "demo", "SceneReady", "TokenCreated", "PhaseReady")

	must(t, k8s.Delete(context.Background(), x))
	eventually(t, 30*time.Second, "the session's objects deleted with it", func() error {
		var ds appsv1.DeploymentList
		var ss corev1.SecretList
		must(t, k8s.List(context.Background(), &ds, client.InNamespace(ns)))
		must(t, k8s.List(context.Background(), &ss, client.InNamespace(ns), client.MatchingLabels{"instantxr.dev/session": "demo"}))
		if len(ds.Items)+len(ss.Items) > 0 {
			return fmt.Errorf("%d deployments, %d secrets left", len(ds.Items), len(ss.Items))
		}
		return nil
	})
}

// startEncoder runs the real encoder (`instantxr encoder`) on loopback; the session controller's probe asks it
// who is watching, as it asks an encoder pod in a cluster.
func startEncoder(t *testing.T, token string) string {
	t.Helper()
	py := os.Getenv("INSTANTXR_PYTHON")
	if py == "" {
		py, _ = filepath.Abs(filepath.Join("..", "..", "..", ".venv", "bin", "python"))
	}
	if _, err := os.Stat(py); err != nil {
		t.Skipf("needs the project's Python (%s) for a real encoder: run make deps", py)
	}
	l, err := net.Listen("tcp", "127.0.0.1:0")
	must(t, err)
	port := l.Addr().(*net.TCPAddr).Port
	l.Close()
	cmd := exec.Command(py, "-m", "instantxr.encoder", "--port", fmt.Sprint(port), "--eye-width", "64")
	cmd.Env = append(os.Environ(), "INSTANTXR_TOKEN="+token, "INSTANTXR_RENDERER_TOKEN=renderer-"+token)
	cmd.Stderr = os.Stderr
	must(t, cmd.Start())
	t.Cleanup(func() { _ = cmd.Process.Kill(); _ = cmd.Wait() })
	url := fmt.Sprintf("http://127.0.0.1:%d", port)
	eventually(t, 30*time.Second, "the encoder", func() error {
		resp, err := http.Get(url + "/healthz")
		if err == nil {
			resp.Body.Close()
		}
		return err
	})
	return url
}

// watchSession is a headset: it says hello with the token and stays until closed.
func watchSession(t *testing.T, base, token string) *websocket.Conn {
	t.Helper()
	ws, err := websocket.Dial(strings.Replace(base, "http", "ws", 1)+"/session", "", base)
	must(t, err)
	proj := []float64{1, 0, 0, 0, 0, 1.33, 0, 0, 0, 0, -1, -1, 0, 0, -0.1, 0}
	hello := map[string]any{"type": "hello", "version": 1, "token": token,
		"eyes": []any{map[string]any{"viewport": []int{0, 0, 64, 48}, "projection": proj}}}
	must(t, websocket.JSON.Send(ws, hello))
	var config map[string]any
	must(t, websocket.JSON.Receive(ws, &config))
	if config["type"] != "config" {
		t.Fatalf("the encoder answered %v", config)
	}
	return ws
}

// passes waits until the controller has asked who watches the session n more times: that many reconcile
// passes have seen whatever the test set up before.
func passes(t *testing.T, ns, name string, n int) {
	t.Helper()
	from := probe.times(ns, name)
	eventually(t, 15*time.Second, fmt.Sprintf("%d reconcile passes of %s", n, name), func() error {
		if got := probe.times(ns, name) - from; got < n {
			return fmt.Errorf("%d passes", got)
		}
		return nil
	})
}

// stillAt fails now (no waiting) unless the deployment wants `want` replicas.
func stillAt(t *testing.T, ns, name string, want int32, why string) {
	t.Helper()
	d, err := deployment(t, ns, name)
	must(t, err)
	if *d.Spec.Replicas != want {
		t.Fatalf("%s: %d replicas", why, *d.Spec.Replicas)
	}
}

func TestAnIdleSessionScalesToZeroAndComesBackWhenAClientConnects(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = startEncoder(t, "tok")
	defer func() { probe.url = "" }()
	readyScene(t, ns, "room")
	x := newSession(ns, "idle", "room", 3)
	x.Spec.IdleTimeout = &metav1.Duration{Duration: time.Minute}
	must(t, k8s.Create(context.Background(), x))
	replicas(t, ns, "idle-renderer", 3)
	markReady(t, ns, "idle-encoder")
	markReady(t, ns, "idle-renderer")
	passes(t, ns, "idle", 3)
	stillAt(t, ns, "idle-renderer", 3, "idle before its timeout")

	clock.Advance(61 * time.Second) // nobody watched for longer than the timeout
	replicas(t, ns, "idle-renderer", 0)
	x = waitSession(t, ns, "idle", "Idle", func(x *v1.XRSession) bool { return x.Status.Phase == v1.PhaseIdle })
	if c := condition(x.Status.Conditions, v1.Ready); c.Reason != "Idle" {
		t.Errorf("Ready while idle: %+v", c)
	}

	if v := gauge(t, "instantxr_session_renderers", map[string]string{"session": "idle", "state": "wanted"}); v != 0 {
		t.Errorf("metric: %v renderers wanted while idle", v)
	}
	ws := watchSession(t, probe.url, "tok")
	replicas(t, ns, "idle-renderer", 3) // a client: the renderers come back
	waitSession(t, ns, "idle", "a client counted", func(x *v1.XRSession) bool {
		return x.Status.Clients == 1 && x.Status.Phase != v1.PhaseIdle
	})
	clock.Advance(2 * time.Minute) // longer than the timeout, but someone is watching
	passes(t, ns, "idle", 3)
	stillAt(t, ns, "idle-renderer", 3, "scaled down while watched")

	if v := gauge(t, "instantxr_session_clients", map[string]string{"session": "idle"}); v != 1 {
		t.Errorf("metric: %v clients", v)
	}
	ws.Close()
	waitSession(t, ns, "idle", "the client gone", func(x *v1.XRSession) bool { return x.Status.Clients == 0 })
	passes(t, ns, "idle", 2)
	stillAt(t, ns, "idle-renderer", 3, "scaled down as the last client left, not a timeout later")
	clock.Advance(61 * time.Second)
	replicas(t, ns, "idle-renderer", 0)
	expectEvents(t, ns, "idle", "PhaseIdle")
}

func TestAnIdleSessionThatShouldEndEnds(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = startEncoder(t, "tok")
	defer func() { probe.url = "" }()
	readyScene(t, ns, "room")
	x := newSession(ns, "brief", "room", 1)
	x.Spec.IdleTimeout = &metav1.Duration{Duration: time.Minute}
	x.Spec.OnIdle = "End"
	must(t, k8s.Create(context.Background(), x))
	replicas(t, ns, "brief-renderer", 1)
	markReady(t, ns, "brief-encoder")
	passes(t, ns, "brief", 2)
	clock.Advance(61 * time.Second)
	x = waitSession(t, ns, "brief", "Ended", func(x *v1.XRSession) bool { return x.Status.Phase == v1.PhaseEnded })
	if c := condition(x.Status.Conditions, v1.Ready); c.Reason != "Ended" || x.Status.URL != "" {
		t.Errorf("ended session: %+v", x.Status)
	}
	eventually(t, 10*time.Second, "its pods and service gone", func() error {
		var ds appsv1.DeploymentList
		var svcs corev1.ServiceList
		must(t, k8s.List(context.Background(), &ds, client.InNamespace(ns)))
		must(t, k8s.List(context.Background(), &svcs, client.InNamespace(ns)))
		if len(ds.Items)+len(svcs.Items) > 0 {
			return fmt.Errorf("%d deployments, %d services", len(ds.Items), len(svcs.Items))
		}
		return nil
	})
	expectEvents(t, ns, "brief", "Ended")
}

// gauge reads one series of the operator's metrics registry (what /metrics serves).
func gauge(t *testing.T, name string, labels map[string]string) float64 {
	t.Helper()
	families, err := metrics.Registry.Gather()
	must(t, err)
	for _, f := range families {
		if f.GetName() != name {
			continue
		}
	series:
		for _, m := range f.GetMetric() {
			have := map[string]string{}
			for _, l := range m.GetLabel() {
				have[l.GetName()] = l.GetValue()
			}
			for k, v := range labels {
				if have[k] != v {
					continue series
				}
			}
			return m.GetGauge().GetValue()
		}
	}
	t.Fatalf("no %s%v", name, labels)
	return 0
}

func TestAnIngressWithoutAHostSaysSoUntilItHasOne(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	readyScene(t, ns, "room")
	x := newSession(ns, "walk", "room", 1)
	x.Spec.Ingress = &v1.IngressSpec{} // no host, and this operator has no ingress domain
	must(t, k8s.Create(context.Background(), x))
	waitSession(t, ns, "walk", "NoIngressHost", func(x *v1.XRSession) bool {
		c := meta.FindStatusCondition(x.Status.Conditions, v1.Ready)
		return c != nil && c.Reason == "NoIngressHost" && strings.Contains(c.Message, "ingress.domain")
	})
	if _, err := deployment(t, ns, "walk-encoder"); err == nil {
		t.Error("a session whose Ingress cannot be named must not start")
	}
	eventually(t, 10*time.Second, "giving the host", func() error {
		var cur v1.XRSession
		if err := k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "walk"}, &cur); err != nil {
			return err
		}
		cur.Spec.Ingress.Host = "walk.xr.example.org"
		return k8s.Update(context.Background(), &cur)
	})
	waitSession(t, ns, "walk", "its URL through the Ingress", func(x *v1.XRSession) bool {
		return x.Status.URL == "https://walk.xr.example.org/"
	})
	eventually(t, 10*time.Second, "the Ingress", func() error {
		var ing networkingv1.Ingress
		if err := k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "walk-encoder"}, &ing); err != nil {
			return err
		}
		if ing.Spec.Rules[0].Host != "walk.xr.example.org" {
			return fmt.Errorf("host %q", ing.Spec.Rules[0].Host)
		}
		return nil
	})
}

// Before: the operator watched every Secret of the cluster (get/list/watch/delete everywhere, all cached in
// its 256 Mi). Now its cache holds only the session token Secrets it made.
func TestTheOperatorSeesOnlyItsOwnSecrets(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	ctx := context.Background()
	other := &corev1.Secret{ObjectMeta: metav1.ObjectMeta{Name: "db-password", Namespace: ns},
		StringData: map[string]string{"password": "hunter2"}}
	must(t, k8s.Create(ctx, other))
	readyScene(t, ns, "room")
	must(t, k8s.Create(ctx, newSession(ns, "mine", "room", 1)))
	eventually(t, 15*time.Second, "the session's token secret in the operator's cache", func() error {
		return operator.Get(ctx, types.NamespacedName{Namespace: ns, Name: "mine-token"}, &corev1.Secret{})
	})
	var seen corev1.SecretList
	must(t, operator.List(ctx, &seen, client.InNamespace(ns)))
	if len(seen.Items) != 1 || seen.Items[0].Name != "mine-token" {
		t.Errorf("the operator's cache holds %d secrets here, want only mine-token", len(seen.Items))
	}
	if err := operator.Get(ctx, types.NamespacedName{Namespace: ns, Name: "db-password"}, &corev1.Secret{}); err == nil {
		t.Error("another application's Secret is in the operator's cache")
	}
}
