package objects

import (
	"reflect"
	"strings"
	"testing"
	"time"

	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/api/resource"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"sigs.k8s.io/yaml"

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
	before := plan[2].Hash
	s.Spec.Training.Sampler = "proposal"
	proposal := Plan(s)
	if a := strings.Join(StageJob(s, proposal, 2, cfg).Spec.Template.Spec.Containers[0].Args, " "); !strings.Contains(a, "--seconds 600 --sampler proposal ") {
		t.Errorf("train args %q: the sampler is passed on", a)
	}
	if proposal[2].Hash == before {
		t.Error("another sampler is another model: the scene retrains")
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
		ShapeConfigMap(x, 3).Data[KeyRenderersExpected] != "3" {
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
	if ServiceURL(x, cfg) != "http://localhost:8080/" || PortForward(x) != "kubectl -n ns port-forward svc/s-encoder 8080:8080" {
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
	nps := NetworkPolicies(x, Config{})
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

// podsOf are the pod templates of every kind of workload pod: each stage's Job (the train pod with its pose
// import, the assets pod with its align step), the encoder and the renderers.
func podsOf(cfg Config) map[string]corev1.PodTemplateSpec {
	s := scene()
	s.Spec.Photos.HasPoses = true
	s.Spec.Assets = []v1.Asset{{Name: "cube", Source: "https://x/cube.glb"}}
	plan := Plan(s)
	x := &v1.XRSession{ObjectMeta: metav1.ObjectMeta{Name: "s", Namespace: "ns"}, Spec: v1.XRSessionSpec{SceneRef: "room"}}
	return map[string]corev1.PodTemplateSpec{
		"fetch": StageJob(s, plan, 0, cfg).Spec.Template, "train": StageJob(s, plan, 2, cfg).Spec.Template,
		"assets": StageJob(s, plan, 3, cfg).Spec.Template, "encoder": EncoderDeployment(x, cfg).Spec.Template,
		"renderer": RendererDeployment(x, s, "/data/scene-abc", 1, cfg).Spec.Template,
	}
}

func TestTheConfigurationReachesEveryWorkloadPod(t *testing.T) {
	cfg := Config{
		ImagePullSecrets: []corev1.LocalObjectReference{{Name: "regcred"}},
		PodAnnotations:   map[string]string{"prometheus.io/scrape": "true"},
		// the operator's own keys: its selectors and NetworkPolicies find pods by them
		PodLabels: map[string]string{"team": "xr", LabelComponent: "mine", LabelSession: "other",
			"app.kubernetes.io/part-of": "mine"},
		PodSecurityContext: &corev1.PodSecurityContext{RunAsUser: ptr(int64(4242)), FSGroup: ptr(int64(4242))},
		SecurityContext:    &corev1.SecurityContext{ReadOnlyRootFilesystem: ptr(false)},
		Workloads: Workloads{
			Encoder: Workload{NodeSelector: map[string]string{"pool": "cpu"},
				Resources: corev1.ResourceRequirements{Requests: corev1.ResourceList{corev1.ResourceCPU: resource.MustParse("1")}}},
			Renderer: Workload{NodeSelector: map[string]string{"pool": "gpu"},
				Tolerations: []corev1.Toleration{{Key: "nvidia.com/gpu", Operator: corev1.TolerationOpExists}}},
			Jobs: Workload{NodeSelector: map[string]string{"pool": "batch"},
				Resources: corev1.ResourceRequirements{Limits: corev1.ResourceList{corev1.ResourceMemory: resource.MustParse("2Gi")}}},
		},
	}.Defaults()
	pool := map[string]string{"fetch": "batch", "train": "batch", "assets": "batch", "encoder": "cpu", "renderer": "gpu"}
	for kind, pod := range podsOf(cfg) {
		ps := pod.Spec
		if len(ps.ImagePullSecrets) != 1 || ps.ImagePullSecrets[0].Name != "regcred" {
			t.Errorf("%s: pull secrets %v", kind, ps.ImagePullSecrets)
		}
		if pod.Annotations["prometheus.io/scrape"] != "true" {
			t.Errorf("%s: annotations %v", kind, pod.Annotations)
		}
		l := pod.Labels
		if l["team"] != "xr" || l[LabelComponent] == "mine" || l[LabelSession] == "other" || l[LabelName] != "instantxr" ||
			l["app.kubernetes.io/part-of"] != "" {
			t.Errorf("%s: the configuration's labels are added, never the operator's own: %v", kind, l)
		}
		if *ps.SecurityContext.RunAsUser != 4242 || ps.SecurityContext.RunAsNonRoot != nil {
			t.Errorf("%s: the configured pod security context replaces the default: %+v", kind, ps.SecurityContext)
		}
		for _, c := range append(ps.InitContainers, ps.Containers...) {
			if *c.SecurityContext.ReadOnlyRootFilesystem || c.SecurityContext.Capabilities != nil {
				t.Errorf("%s/%s: the configured security context replaces the default: %+v", kind, c.Name, c.SecurityContext)
			}
		}
		if ps.NodeSelector["pool"] != pool[kind] || (kind == "renderer") != (len(ps.Tolerations) == 1) {
			t.Errorf("%s: runs where its kind is placed: %v %v", kind, ps.NodeSelector, ps.Tolerations)
		}
	}
	pods := podsOf(cfg)
	if c := pods["encoder"].Spec.Containers[0]; c.Resources.Requests.Cpu().Value() != 1 {
		t.Errorf("encoder resources %+v", c.Resources)
	}
	for _, kind := range []string{"fetch", "assets", "train"} {
		for _, c := range pods[kind].Spec.InitContainers {
			if c.Resources.Limits.Memory().String() != "2Gi" {
				t.Errorf("%s/%s: init steps take the Jobs' resources: %+v", kind, c.Name, c.Resources)
			}
		}
	}
	if pods["fetch"].Spec.Containers[0].Resources.Limits.Memory().String() != "2Gi" ||
		pods["assets"].Spec.Containers[0].Resources.Limits.Memory().String() != "2Gi" {
		t.Error("fetch and assets take the Jobs' resources")
	}
	if r := pods["train"].Spec.Containers[0].Resources; len(r.Limits) != 0 {
		t.Errorf("training takes the Scene's resources (here none), not the light stages': %+v", r)
	}
	// every object owns its security contexts: a change to one pod's is no change to the configuration's
	*pods["encoder"].Spec.SecurityContext.RunAsUser = 1
	if *cfg.PodSecurityContext.RunAsUser != 4242 || *podsOf(cfg)["renderer"].Spec.SecurityContext.RunAsUser != 4242 {
		t.Error("the pods share the configuration's security context")
	}
}

func TestWithoutPodSettingsThePodsAreWhatTheyWere(t *testing.T) {
	// An operator upgrade that configures nothing new must change no pod (a new template restarts sessions),
	// and empty security contexts in a file drop none of the defaults' restrictions.
	empty := Config{PodSecurityContext: &corev1.PodSecurityContext{}, SecurityContext: &corev1.SecurityContext{}}
	for _, cfg := range []Config{Config{}.Defaults(), empty.Defaults()} {
		for kind, pod := range podsOf(cfg) {
			ps := pod.Spec
			if !reflect.DeepEqual(ps.SecurityContext, podSecurity()) || ps.ImagePullSecrets != nil || pod.Annotations != nil {
				t.Errorf("%s: %+v %v %v", kind, ps.SecurityContext, ps.ImagePullSecrets, pod.Annotations)
			}
			for _, c := range append(ps.InitContainers, ps.Containers...) {
				if !reflect.DeepEqual(c.SecurityContext, containerSecurity(true)) {
					t.Errorf("%s/%s: %+v", kind, c.Name, c.SecurityContext)
				}
			}
		}
	}
}

func TestTheFlatKeysStillApplyWhereAKindSaysNothing(t *testing.T) {
	gpu := corev1.ResourceRequirements{Limits: corev1.ResourceList{"nvidia.com/gpu": resource.MustParse("1")}}
	cpu := corev1.ResourceRequirements{Requests: corev1.ResourceList{corev1.ResourceCPU: resource.MustParse("500m")}}
	tol := []corev1.Toleration{{Key: "gpu", Operator: corev1.TolerationOpExists}}
	old := Config{NodeSelector: map[string]string{"gpu": "yes"}, Tolerations: tol, RendererResources: gpu,
		EncoderResources: cpu}
	for _, cfg := range []Config{old, old.Defaults()} { // the builders do not depend on Defaults
		pods := podsOf(cfg)
		for kind, pod := range pods {
			if pod.Spec.NodeSelector["gpu"] != "yes" || len(pod.Spec.Tolerations) != 1 {
				t.Errorf("%s: nodeSelector and tolerations apply to every kind of pod: %v", kind, pod.Spec.NodeSelector)
			}
		}
		if pods["renderer"].Spec.Containers[0].Resources.Limits["nvidia.com/gpu"] != resource.MustParse("1") ||
			pods["encoder"].Spec.Containers[0].Resources.Requests.Cpu().MilliValue() != 500 {
			t.Error("rendererResources and encoderResources apply")
		}
	}
	cfg := old
	cfg.Workloads.Encoder.NodeSelector = map[string]string{"pool": "cpu"}
	cfg.Workloads.Renderer.Resources = corev1.ResourceRequirements{Limits: corev1.ResourceList{"nvidia.com/gpu": resource.MustParse("2")}}
	pods := podsOf(cfg)
	if ns := pods["encoder"].Spec.NodeSelector; ns["pool"] != "cpu" || ns["gpu"] != "" || pods["renderer"].Spec.NodeSelector["gpu"] != "yes" {
		t.Errorf("a kind's own node selector replaces the flat one for that kind only: %v", ns)
	}
	if g := pods["renderer"].Spec.Containers[0].Resources.Limits["nvidia.com/gpu"]; g != resource.MustParse("2") {
		t.Errorf("workloads.renderer.resources wins over rendererResources: %v", g)
	}
	if got := cfg.Defaults().Workloads.Jobs.NodeSelector["gpu"]; got != "yes" {
		t.Error("the configuration as the operator prints it (--check-config) shows what each kind gets")
	}
}

func TestTheConfigurationFileIsReadStrictly(t *testing.T) {
	file := `
imagePullSecrets: [{name: regcred}]
podAnnotations: {a: b}
podLabels: {team: xr}
podSecurityContext: {runAsUser: 4242}
securityContext: {readOnlyRootFilesystem: false}
workloads:
  encoder: {nodeSelector: {pool: cpu}, tolerations: [], resources: {requests: {cpu: 500m}}}
  renderer: {resources: {limits: {nvidia.com/gpu: 1}}}
  jobs: {resources: {limits: {memory: 2Gi}}}
`
	var cfg Config
	if err := yaml.UnmarshalStrict([]byte(file), &cfg); err != nil || cfg.Validate() != nil {
		t.Fatal(err)
	}
	if cfg.Workloads.Jobs.Resources.Limits.Memory().String() != "2Gi" || *cfg.PodSecurityContext.RunAsUser != 4242 {
		t.Errorf("%+v", cfg)
	}
	if err := yaml.UnmarshalStrict([]byte("workloads: {encoder: {nodeSelectors: {a: b}}}"), &cfg); err == nil {
		t.Error("a mistyped key inside workloads is refused")
	}
	bad := Config{PodLabels: map[string]string{"team": "xr", LabelSession: "x", "app.kubernetes.io/part-of": "y"}}
	if err := bad.Validate(); err == nil || !strings.Contains(err.Error(), "app.kubernetes.io/part-of, instantxr.dev/session") {
		t.Errorf("the operator's own label keys are refused: %v", err)
	}
}

func TestATestPatternAnnotationGivesRenderersOfAKnownSpeed(t *testing.T) {
	x := &v1.XRSession{ObjectMeta: metav1.ObjectMeta{Name: "s", Namespace: "ns",
		Annotations: map[string]string{AnnotationTestPattern: "120"}}}
	args := func() string {
		return strings.Join(RendererDeployment(x, scene(), "/d", 1, Config{}.Defaults()).Spec.Template.Spec.Containers[0].Args, " ")
	}
	if !strings.Contains(args(), "--encoder ws://s-encoder:8080/renderers --synthetic 120") {
		t.Errorf("renderer args %q", args())
	}
	for _, bad := range []string{"NaN", "-5", "1e9", "fast"} {
		x.Annotations[AnnotationTestPattern] = bad
		if strings.Contains(args(), "--synthetic") {
			t.Errorf("%q: renderer args %q", bad, args())
		}
	}
}
