package objects

import (
	"reflect"
	"strings"
	"testing"
	"time"

	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/api/resource"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

const sha = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef"

func scene() *v1.Scene {
	steps := int64(3000)
	return &v1.Scene{ObjectMeta: metav1.ObjectMeta{Name: "room", Namespace: "ns"}, Spec: v1.SceneSpec{
		Photos:   v1.PhotoSource{URL: "https://x/room.tar.gz", SHA256: sha},
		Training: v1.TrainingBudget{Steps: &steps, Duration: &metav1.Duration{Duration: 10 * time.Minute}},
	}}
}

func TestAStageHashCoversItsInputsAndEveryEarlierStage(t *testing.T) {
	a := Plan(scene())
	if len(a) != 4 || a[0].Name != StageFetch || a[3].Name != StageAssets || !a[3].Skip || a[1].Skip {
		t.Fatalf("plan %+v", a)
	}
	s := scene()
	steps := int64(9000)
	s.Spec.Training.Steps = &steps
	b := Plan(s)
	if a[0].Hash != b[0].Hash || a[1].Hash != b[1].Hash || a[2].Hash == b[2].Hash || a[3].Hash == b[3].Hash {
		t.Error("a training change must rerun training and what follows, nothing before")
	}
	s = scene()
	s.Spec.Photos.SHA256 = strings.Repeat("f", 64)
	c := Plan(s)
	for i := range c {
		if c[i].Hash == a[i].Hash {
			t.Errorf("new photos must rerun %s", c[i].Name)
		}
	}
	s = scene()
	s.Spec.Assets = []v1.Asset{{Name: "cube", Source: "https://x/cube.glb"}}
	d := Plan(s)
	if d[2].Hash != a[2].Hash || d[3].Hash == a[3].Hash || d[3].Skip {
		t.Error("an asset change reruns only the assets stage")
	}
	s = scene()
	s.Spec.Photos.HasPoses = true
	if p := Plan(s); !p[1].Skip || p[2].Hash == a[2].Hash {
		t.Error("given poses skip SfM (and change what training starts from)")
	}
}

func TestStageJobs(t *testing.T) {
	s := scene()
	plan := Plan(s)
	cfg := Config{NodeSelector: map[string]string{"gpu": "yes"}}.Defaults()
	fetch := StageJob(s, plan, 0, cfg)
	c := fetch.Spec.Template.Spec.Containers[0]
	want := []string{"fetch", "https://x/room.tar.gz", "--sha256", sha, "--out", photosDir(plan), "--report", ReportPath}
	if strings.Join(c.Args, " ") != strings.Join(want, " ") || c.Command[0] != "instantxr" || c.Image != cfg.RendererImage {
		t.Errorf("fetch container %v %v %s", c.Command, c.Args, c.Image)
	}
	if c.TerminationMessagePolicy != corev1.TerminationMessageFallbackToLogsOnError || *fetch.Spec.BackoffLimit != 2 {
		t.Error("failures must say why (the log's end when no report was written) and retry twice")
	}
	ps := fetch.Spec.Template.Spec
	if !*ps.SecurityContext.RunAsNonRoot || *ps.AutomountServiceAccountToken || !*c.SecurityContext.ReadOnlyRootFilesystem ||
		*c.SecurityContext.AllowPrivilegeEscalation || ps.NodeSelector["gpu"] != "yes" {
		t.Error("workloads run non-root, read-only, without API credentials, where the config schedules them")
	}
	if !strings.HasPrefix(fetch.Name, "room-fetch-") || len(fetch.Name) != len("room-fetch-")+10 {
		t.Errorf("job name %q", fetch.Name)
	}
	s.Spec.Resources = corev1.ResourceRequirements{Limits: corev1.ResourceList{"nvidia.com/gpu": resource.MustParse("1")}}
	train := StageJob(s, plan, 2, cfg)
	tc := train.Spec.Template.Spec.Containers[0]
	if a := strings.Join(tc.Args, " "); !strings.Contains(a, "train "+posesDir(plan)+" "+SceneDir(plan)+" --steps 3000 --seconds 600") {
		t.Errorf("train args %q", a)
	}
	if tc.Resources.Limits["nvidia.com/gpu"] != resource.MustParse("1") || *train.Spec.ActiveDeadlineSeconds != 600+1800 {
		t.Error("training gets the scene's GPUs and a deadline past its budget")
	}
	if len(train.Spec.Template.Spec.InitContainers) != 0 {
		t.Error("no pose import when SfM made the poses")
	}
}

func TestPhotosOnAVolumeAreMountedReadOnly(t *testing.T) {
	s := scene()
	s.Spec.Photos = v1.PhotoSource{PVC: &v1.PVCPath{ClaimName: "uploads", Path: "room1"}, HasPoses: true}
	plan := Plan(s)
	job := StageJob(s, plan, 0, Config{}.Defaults())
	vols := job.Spec.Template.Spec.Volumes
	if len(vols) != 3 || vols[2].PersistentVolumeClaim.ClaimName != "uploads" || !vols[2].PersistentVolumeClaim.ReadOnly {
		t.Errorf("volumes %+v", vols)
	}
	if a := job.Spec.Template.Spec.Containers[0].Args; a[1] != "/source/room1" {
		t.Errorf("fetch args %v", a)
	}
	train := StageJob(s, plan, 2, Config{}.Defaults())
	if ic := train.Spec.Template.Spec.InitContainers; len(ic) != 1 || ic[0].Args[len(ic[0].Args)-1] != "--require-poses" {
		t.Errorf("init containers %+v", ic)
	}
}

func TestNamesFitADNSLabelAndKeepTheirHash(t *testing.T) {
	long := strings.Repeat("a", 80)
	n := name(long, "train", "0123456789")
	if len(n) > 63 || !strings.HasSuffix(n, "-train-0123456789") {
		t.Errorf("%q (%d)", n, len(n))
	}
	if name("room", "data") != "room-data" {
		t.Error(name("room", "data"))
	}
}

func TestSessionObjects(t *testing.T) {
	x := &v1.XRSession{ObjectMeta: metav1.ObjectMeta{Name: "s", Namespace: "ns"},
		Spec: v1.XRSessionSpec{SceneRef: "room", Renderers: 3, EyeWidth: 800, FPS: 72, Mode: "tiles", Stereo: ptr(false)}}
	cfg := Config{RendererResources: corev1.ResourceRequirements{Limits: corev1.ResourceList{
		"nvidia.com/gpu": resource.MustParse("1")}}, EncoderResources: corev1.ResourceRequirements{
		Requests: corev1.ResourceList{corev1.ResourceCPU: resource.MustParse("500m")}}}.Defaults()
	enc := EncoderDeployment(x, cfg)
	if enc.Spec.Template.Spec.Containers[0].Resources.Requests.Cpu().MilliValue() != 500 {
		t.Error("the encoder's CPU request comes from the configuration")
	}
	a := strings.Join(enc.Spec.Template.Spec.Containers[0].Args, " ")
	if !strings.Contains(a, "--eye-width 800 --fps 72 --mode tiles") || !strings.HasSuffix(a, " --mono") || *enc.Spec.Replicas != 1 {
		t.Errorf("encoder %q", a)
	}
	x.Spec.Foveation = "off" // the CRD's default: an upgraded operator must not change a live session's pods
	a = strings.Join(EncoderDeployment(x, cfg).Spec.Template.Spec.Containers[0].Args, " ")
	if strings.Contains(a, "--foveation") || strings.Contains(a, "--dynamic-resolution") || strings.Contains(a, "--no-reuse") {
		t.Errorf("rendering less is the encoder's default unless the spec says otherwise: %q", a)
	}
	x.Spec.Foveation, x.Spec.DynamicResolution, x.Spec.Reuse = "high", true, ptr(false)
	a = strings.Join(EncoderDeployment(x, cfg).Spec.Template.Spec.Containers[0].Args, " ")
	if !strings.Contains(a, "--foveation high") || !strings.Contains(a, "--dynamic-resolution") || !strings.Contains(a, "--no-reuse") {
		t.Errorf("the session's foveation, dynamic resolution and reuse reach the encoder: %q", a)
	}
	x.Spec.Foveation, x.Spec.DynamicResolution, x.Spec.Reuse = "", false, nil
	if live, ready := enc.Spec.Template.Spec.Containers[0].LivenessProbe, enc.Spec.Template.Spec.Containers[0].ReadinessProbe; live.PeriodSeconds*live.FailureThreshold < 60 || live.TimeoutSeconds < ready.TimeoutSeconds {
		t.Errorf("a liveness probe restarts the encoder, ending the session: it must wait out a busy node (%+v)", live)
	}
	// "N of M renderers": M from a mounted ConfigMap the encoder re-reads, so scaling never restarts it
	if !strings.Contains(a, "--renderers-expected-file /etc/instantxr/shape/renderers-expected") ||
		enc.Spec.Template.Spec.Volumes[1].ConfigMap.Name != "s-shape" ||
		ShapeConfigMap(x).Data[KeyRenderersExpected] != "3" {
		t.Errorf("the encoder reads the renderer count from the shape ConfigMap: %q", a)
	}
	x2 := x.DeepCopy()
	x2.Spec.Renderers = 7
	if !reflect.DeepEqual(EncoderDeployment(x2, cfg).Spec, enc.Spec) {
		t.Error("a new renderer count changes the encoder's pod: it would restart, ending the session")
	}
	if env := enc.Spec.Template.Spec.Containers[0].Env[0]; env.ValueFrom.SecretKeyRef.Name != "s-token" {
		t.Error("the token comes from the session's secret, never the pod spec")
	}
	r := RendererDeployment(x, scene(), "/data/scene-abc", 3, cfg)
	rc := r.Spec.Template.Spec.Containers[0]
	for _, c := range []corev1.Container{enc.Spec.Template.Spec.Containers[0], rc} {
		if strings.Contains(strings.Join(c.Args, " "), "token") || strings.Contains(strings.Join(c.Args, " "), "$(") {
			t.Errorf("%s: a token in its arguments is visible to every process on the node: %q", c.Name, c.Args)
		}
	}
	if p := enc.Spec.Template.Spec.Containers[0].LivenessProbe.HTTPGet.Path; p != "/healthz" {
		t.Errorf("the encoder's probes need no token: %s", p)
	}
	if *r.Spec.Replicas != 3 || rc.Resources.Limits["nvidia.com/gpu"] != resource.MustParse("1") ||
		rc.Args[1] != "/data/scene-abc" || !rc.VolumeMounts[0].ReadOnly {
		t.Errorf("renderer %v %+v", rc.Args, rc.Resources)
	}
	x.Spec.Resources = &corev1.ResourceRequirements{Limits: corev1.ResourceList{"nvidia.com/gpu": resource.MustParse("2")}}
	if g := RendererDeployment(x, scene(), "/d", 1, cfg).Spec.Template.Spec.Containers[0].Resources.Limits["nvidia.com/gpu"]; g != resource.MustParse("2") {
		t.Error("the session's resources override the chart's defaults")
	}
	if ServiceURL(x, cfg) != "http://s-encoder.ns.svc:8080/" {
		t.Error(ServiceURL(x, cfg))
	}
	x.Spec.Ingress = &v1.IngressSpec{Host: "xr.example.com", TLSSecretName: "tls"}
	ing := Ingress(x, Config{IngressClass: "nginx"})
	if ServiceURL(x, cfg) != "https://xr.example.com/" || *ing.Spec.IngressClassName != "nginx" || ing.Spec.TLS[0].SecretName != "tls" {
		t.Errorf("ingress %+v", ing.Spec)
	}
	sec := Secret(x, "T", "R", cfg)
	if sec.StringData[KeyURL] != "https://xr.example.com/?token=T" || sec.StringData[KeyRendererToken] != "R" {
		t.Errorf("secret %+v", sec.StringData)
	}
	// no host of its own: NAME-NAMESPACE under the operator's domain, and none without one
	x.Spec.Ingress = &v1.IngressSpec{TLSSecretName: "wildcard"}
	dom := Config{IngressDomain: "xr.example.org"}
	ing = Ingress(x, dom)
	if ing.Spec.Rules[0].Host != "s-ns.xr.example.org" || ing.Spec.TLS[0].Hosts[0] != "s-ns.xr.example.org" ||
		ServiceURL(x, dom) != "https://s-ns.xr.example.org/" || IngressHost(x, Config{}) != "" {
		t.Errorf("default host %+v", ing.Spec)
	}
}

func TestReports(t *testing.T) {
	r, ok := ParseReport(`{"steps": 10, "val_psnr": 25.5, "train_seconds": 3.5, "registered": 20}`)
	if !ok || r.Steps != 10 || r.PSNR != 25.5 || r.Registered != 20 {
		t.Errorf("%+v", r)
	}
	if _, ok := ParseReport("Traceback (most recent call last):"); ok {
		t.Error("a crash log is not a report")
	}
}

func TestASessionsRenderersTalkOnlyToItsEncoder(t *testing.T) {
	x := &v1.XRSession{ObjectMeta: metav1.ObjectMeta{Name: "s", Namespace: "ns"}}
	nps := NetworkPolicies(x)
	ren, enc := nps[0].Spec, nps[1].Spec
	if ren.PodSelector.MatchLabels[LabelComponent] != "renderer" || ren.PodSelector.MatchLabels[LabelSession] != "s" {
		t.Errorf("renderer policy selects %v", ren.PodSelector.MatchLabels)
	}
	from := ren.Ingress[0].From[0].PodSelector.MatchLabels
	if from[LabelSession] != "s" || from[LabelComponent] != "encoder" || len(ren.Ingress) != 1 {
		t.Errorf("renderers take traffic from %v", ren.Ingress)
	}
	if to := ren.Egress[0]; to.Ports[0].Port.IntValue() != EncoderPort || to.To[0].PodSelector.MatchLabels[LabelSession] != "s" {
		t.Errorf("renderers reach %v", to)
	}
	if len(enc.Ingress) != 1 || len(enc.Ingress[0].Ports) != 1 || enc.Ingress[0].Ports[0].Port.IntValue() != EncoderPort {
		t.Errorf("the encoder is open on %v", enc.Ingress)
	}
}

func TestTheChartsStorageClassIsTheDefault(t *testing.T) {
	s := scene()
	if DataPVC(s, Config{StorageClassName: "fast"}).Spec.StorageClassName == nil {
		t.Fatal("no class")
	}
	own := "mine"
	s.Spec.Storage.StorageClassName = &own
	if *DataPVC(s, Config{StorageClassName: "fast"}).Spec.StorageClassName != "mine" {
		t.Error("a Scene's own class wins")
	}
}

func TestSceneJobsAreBoundedInTimeAndNetwork(t *testing.T) {
	s := scene()
	plan := Plan(s)
	for i, st := range plan {
		if st.Skip {
			continue
		}
		j := StageJob(s, plan, i, Config{}.Defaults())
		if j.Spec.ActiveDeadlineSeconds == nil || *j.Spec.ActiveDeadlineSeconds <= 0 {
			t.Errorf("%s: a Job without a deadline can hang the Scene forever", st.Name)
		}
	}
	fetchArgs := func(cfg Config) string {
		return strings.Join(StageJob(s, plan, 0, cfg).Spec.Template.Spec.Containers[0].Args, " ")
	}
	if strings.Contains(fetchArgs(Config{}.Defaults()), "--allow-private-networks") ||
		!strings.Contains(fetchArgs(Config{FetchAllowPrivate: true}.Defaults()), "--allow-private-networks") {
		t.Error("fetch reaches private addresses only when the chart allows them")
	}
	np := SceneNetworkPolicy(s, Config{})
	if len(np.Spec.PolicyTypes) != 2 || len(np.Spec.Ingress) != 0 || np.Spec.PodSelector.MatchLabels[LabelScene] != s.Name {
		t.Errorf("scene jobs: no ingress at all, egress limited: %+v", np.Spec)
	}
	blocked := strings.Join(np.Spec.Egress[1].To[0].IPBlock.Except, " ")
	for _, cidr := range []string{"169.254.0.0/16", "127.0.0.0/8", "10.0.0.0/8", "192.168.0.0/16"} {
		if !strings.Contains(blocked, cidr) {
			t.Errorf("scene jobs may reach %s: %s", cidr, blocked)
		}
	}
	if open := strings.Join(SceneNetworkPolicy(s, Config{FetchAllowPrivate: true}).Spec.Egress[1].To[0].IPBlock.Except, " "); strings.Contains(open, "10.0.0.0/8") || !strings.Contains(open, "169.254.0.0/16") {
		t.Errorf("with private networks allowed, only loopback and link-local stay blocked: %s", open)
	}
}
