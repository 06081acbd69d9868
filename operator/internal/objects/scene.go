package objects

import (
	"crypto/sha256"
	"encoding/hex"
	"encoding/json"
	"fmt"
	"path"
	"strconv"
	"time"

	batchv1 "k8s.io/api/batch/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/util/intstr"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// Stage names, in the order they run.
const (
	StageFetch       = "fetch"
	StageReconstruct = "reconstruct"
	StageTrain       = "train"
	StageAssets      = "assets"
)

// Stage is one step of a Scene's pipeline. Its hash covers its own inputs and every earlier stage's, and
// names its output folder on the Scene's volume, so a spec change reruns exactly the stages it reaches.
type Stage struct {
	Name string
	Hash string // hex sha256
	// Skip: nothing to do for this spec (SfM when the photos carry poses, assets when there are none).
	Skip bool
}

func digest(parts ...any) string {
	h := sha256.New()
	for _, p := range parts {
		b, _ := json.Marshal(p) // plain data: never fails
		h.Write(b)
		h.Write([]byte{0})
	}
	return hex.EncodeToString(h.Sum(nil))
}

// Plan is the Scene's pipeline for its current spec.
func Plan(s *v1.Scene) []Stage {
	ph := s.Spec.Photos
	fetch := digest("fetch/1", ph.URL, ph.SHA256, ph.PVC)
	recon := digest("reconstruct/1", fetch, ph.HasPoses)
	budget := s.Spec.Training
	budget.Deadline = nil // bounds the Job, not what it makes: a new deadline retrains nothing
	if budget.Sampler == "grid" {
		budget.Sampler = "" // the default said out loud is the same model
	}
	train := digest("train/1", recon, budget)
	assets := digest("assets/1", train, s.Spec.Assets, s.Spec.Alignment)
	return []Stage{
		{Name: StageFetch, Hash: fetch},
		{Name: StageReconstruct, Hash: recon, Skip: ph.HasPoses},
		{Name: StageTrain, Hash: train},
		// Placing (assets and alignment) is skipped while there is nothing to place and never was; once it
		// ran, it runs again when they are removed, so the artifact loses them too.
		{Name: StageAssets, Hash: assets, Skip: len(s.Spec.Assets) == 0 && s.Spec.Alignment == nil && !placed(s)},
	}
}

// placed says whether the place stage (assets, alignment) has run on this Scene's artifact before.
func placed(s *v1.Scene) bool {
	for _, st := range s.Status.Stages {
		if st.Name == StageAssets && !st.Skipped {
			return true
		}
	}
	return false
}

func short(hash string) string { return hash[:10] }

// Folders on the Scene's volume, each named by the hash of what made it.
func photosDir(p []Stage) string { return path.Join(DataMount, "photos-"+short(p[0].Hash)) }
func posesDir(p []Stage) string  { return path.Join(DataMount, "poses-"+short(p[1].Hash)) }

// SceneDir is the trained scene artifact's folder (the assets stage adds its models there).
func SceneDir(p []Stage) string { return path.Join(DataMount, "scene-"+short(p[2].Hash)) }

// DataClaim is the name of the PersistentVolumeClaim a Scene's artifacts live on.
func DataClaim(s *v1.Scene) string { return name(s.Name, "data") }

// ArtifactURI is where Ready status points: pvc://CLAIM/FOLDER.
func ArtifactURI(s *v1.Scene, p []Stage) string {
	return "pvc://" + DataClaim(s) + "/" + path.Base(SceneDir(p))
}

// JobName is the Job of a stage for one input hash.
func JobName(s *v1.Scene, st Stage) string { return name(s.Name, st.Name, short(st.Hash)) }

// DataPVC is the Scene's volume.
func DataPVC(s *v1.Scene, cfg Config) *corev1.PersistentVolumeClaim {
	st := s.Spec.Storage
	if st.StorageClassName == nil && cfg.StorageClassName != "" {
		st.StorageClassName = ptr(cfg.StorageClassName)
	}
	mode := st.AccessMode
	if mode == "" {
		mode = corev1.ReadWriteOnce
	}
	pvc := &corev1.PersistentVolumeClaim{
		ObjectMeta: metav1.ObjectMeta{Name: DataClaim(s), Namespace: s.Namespace,
			Labels: labels("scene-data", map[string]string{LabelScene: s.Name})},
		Spec: corev1.PersistentVolumeClaimSpec{
			AccessModes:      []corev1.PersistentVolumeAccessMode{mode},
			StorageClassName: st.StorageClassName,
			Resources:        corev1.VolumeResourceRequirements{Requests: corev1.ResourceList{corev1.ResourceStorage: st.Size}},
		},
	}
	if st.Size.IsZero() {
		pvc.Spec.Resources.Requests[corev1.ResourceStorage] = mustQuantity("10Gi")
	}
	return pvc
}

// ProgressPort is where a train pod serves GET /progress (step, PSNR, time left) for the operator to read.
const ProgressPort = 8082

// ReportPath is where every stage writes its one-line JSON result (the container's termination message).
const ReportPath = "/dev/termination-log"

// stageDeadline bounds each stage's Job (a training Job with a duration gets that plus 30 minutes): a
// download that drips or a stage that hangs ends as Failed instead of holding the Scene forever.
var stageDeadline = map[string]time.Duration{StageFetch: time.Hour, StageReconstruct: 6 * time.Hour,
	StageTrain: 24 * time.Hour, StageAssets: time.Hour}

// SceneNetworkPolicy lets a Scene's Job pods reach DNS and, over TCP, public addresses only (private ranges
// too when the chart allows them), never loopback, link-local (cloud metadata) or anything inbound. fetch
// refuses those itself; this is the same rule kept by the network, for whatever else runs in the pod.
func SceneNetworkPolicy(s *v1.Scene, cfg Config) *networkingv1.NetworkPolicy {
	except4 := []string{"169.254.0.0/16", "127.0.0.0/8", "224.0.0.0/4", "240.0.0.0/4"}
	except6 := []string{"fe80::/10", "::1/128", "ff00::/8"}
	if !cfg.FetchAllowPrivate {
		except4 = append(except4, "10.0.0.0/8", "172.16.0.0/12", "192.168.0.0/16", "100.64.0.0/10")
		except6 = append(except6, "fc00::/7")
	}
	tcp, udp := corev1.ProtocolTCP, corev1.ProtocolUDP
	dns := []networkingv1.NetworkPolicyPort{{Protocol: &udp, Port: ptr(intstr.FromInt32(53))},
		{Protocol: &tcp, Port: ptr(intstr.FromInt32(53))}}
	return &networkingv1.NetworkPolicy{
		ObjectMeta: metav1.ObjectMeta{Name: name(s.Name, "jobs"), Namespace: s.Namespace,
			Labels: labels("scene-jobs", map[string]string{LabelScene: s.Name})},
		Spec: networkingv1.NetworkPolicySpec{
			PodSelector: metav1.LabelSelector{MatchLabels: map[string]string{LabelScene: s.Name}},
			PolicyTypes: []networkingv1.PolicyType{networkingv1.PolicyTypeIngress, networkingv1.PolicyTypeEgress},
			Ingress:     operatorIngress(cfg, ProgressPort),
			Egress: []networkingv1.NetworkPolicyEgressRule{
				{Ports: dns},
				{To: []networkingv1.NetworkPolicyPeer{{IPBlock: &networkingv1.IPBlock{CIDR: "0.0.0.0/0", Except: except4}},
					{IPBlock: &networkingv1.IPBlock{CIDR: "::/0", Except: except6}}},
					Ports: []networkingv1.NetworkPolicyPort{{Protocol: &tcp}}},
			},
		},
	}
}

// operatorIngress lets the operator's pods (and nothing else) reach port: where the operator's namespace is
// known (it runs in a pod), only from there; none without it.
func operatorIngress(cfg Config, port int32) []networkingv1.NetworkPolicyIngressRule {
	if cfg.OperatorNamespace == "" {
		return nil
	}
	tcp := corev1.ProtocolTCP
	return []networkingv1.NetworkPolicyIngressRule{{
		From: []networkingv1.NetworkPolicyPeer{{
			NamespaceSelector: &metav1.LabelSelector{MatchLabels: map[string]string{
				"kubernetes.io/metadata.name": cfg.OperatorNamespace}},
			PodSelector: &metav1.LabelSelector{MatchLabels: map[string]string{LabelName: "instantxr",
				LabelComponent: "operator"}},
		}},
		Ports: []networkingv1.NetworkPolicyPort{{Protocol: &tcp, Port: ptr(intstr.FromInt32(port))}},
	}}
}

// StageJob is the Job that runs one stage with the renderer image's `instantxr` commands.
func StageJob(s *v1.Scene, plan []Stage, i int, cfg Config) *batchv1.Job {
	st := plan[i]
	vols := []corev1.Volume{{Name: "data", VolumeSource: corev1.VolumeSource{
		PersistentVolumeClaim: &corev1.PersistentVolumeClaimVolumeSource{ClaimName: DataClaim(s)}}}}
	mounts := []corev1.VolumeMount{{Name: "data", MountPath: DataMount}, {Name: "tmp", MountPath: "/tmp"}}
	vols = append(vols, corev1.Volume{Name: "tmp", VolumeSource: corev1.VolumeSource{EmptyDir: &corev1.EmptyDirVolumeSource{}}})
	var init []corev1.Container
	var args []string
	// The light stages and init steps take the chart's Job resources; reconstruct and train the Scene's.
	w := cfg.workloads().Jobs
	resources := w.Resources
	deadline := ptr(int64(stageDeadline[st.Name].Seconds()))
	switch st.Name {
	case StageFetch:
		ph := s.Spec.Photos
		if ph.PVC != nil {
			vols = append(vols, corev1.Volume{Name: "source", VolumeSource: corev1.VolumeSource{
				PersistentVolumeClaim: &corev1.PersistentVolumeClaimVolumeSource{ClaimName: ph.PVC.ClaimName, ReadOnly: true}}})
			mounts = append(mounts, corev1.VolumeMount{Name: "source", MountPath: "/source", ReadOnly: true})
			args = []string{"fetch", path.Join("/source", ph.PVC.Path)}
		} else {
			args = []string{"fetch", ph.URL, "--sha256", ph.SHA256}
			if cfg.FetchAllowPrivate {
				args = append(args, "--allow-private-networks")
			}
		}
		args = append(args, "--out", photosDir(plan))
	case StageReconstruct:
		args = []string{"reconstruct", photosDir(plan), posesDir(plan), "--force-sfm"}
		resources = s.Spec.Resources
	case StageTrain:
		if s.Spec.Photos.HasPoses { // the photos' own poses, imported (no SfM) before training, in the same pod
			init = append(init, workload("import-poses", cfg, []string{"reconstruct", photosDir(plan), posesDir(plan),
				"--require-poses"}, mounts, w.Resources))
		}
		args = append([]string{"train", posesDir(plan), SceneDir(plan)}, trainArgs(s.Spec.Training)...)
		args = append(args, "--progress-port", strconv.Itoa(ProgressPort))
		resources = s.Spec.Resources
		if d := s.Spec.Training.Duration; d != nil {
			deadline = ptr(int64(d.Seconds()) + 1800) // the budget, plus loading and saving
		}
		if d := s.Spec.Training.Deadline; d != nil {
			deadline = ptr(int64(d.Seconds()))
		}
	case StageAssets:
		// The alignment first (scene.json: where the scene stands), then the assets (in metres) placed in it.
		init = append(init, workload("align", cfg, append([]string{"align", SceneDir(plan)},
			alignArgs(s.Spec.Alignment)...), mounts, w.Resources))
		spec, _ := json.Marshal(s.Spec.Assets)
		if s.Spec.Assets == nil {
			spec = []byte("[]")
		}
		args = []string{"asset", "sync", SceneDir(plan), "--photos", photosDir(plan), "--spec", string(spec)}
		if cfg.FetchAllowPrivate {
			args = append(args, "--allow-private-networks")
		}
	}
	args = append(args, "--report", ReportPath)
	c := workload(st.Name, cfg, args, mounts, resources)
	if st.Name == StageTrain {
		c.Ports = []corev1.ContainerPort{{Name: "progress", ContainerPort: ProgressPort}}
	}
	pod := podSpec(cfg, w, []corev1.Container{c}, vols)
	pod.RestartPolicy, pod.InitContainers = corev1.RestartPolicyNever, init
	return &batchv1.Job{
		ObjectMeta: metav1.ObjectMeta{Name: JobName(s, st), Namespace: s.Namespace,
			Labels:      labels("scene-"+st.Name, map[string]string{LabelScene: s.Name, LabelStage: st.Name}),
			Annotations: map[string]string{"instantxr.dev/input-hash": st.Hash}},
		Spec: batchv1.JobSpec{
			BackoffLimit:          ptr(int32(2)), // the Job controller retries a failed pod with exponential backoff
			ActiveDeadlineSeconds: deadline,
			Template: corev1.PodTemplateSpec{
				ObjectMeta: podMeta(cfg, labels("scene-"+st.Name, map[string]string{LabelScene: s.Name})),
				Spec:       pod,
			},
		},
	}
}

func workload(nm string, cfg Config, args []string, mounts []corev1.VolumeMount,
	res corev1.ResourceRequirements) corev1.Container {
	return corev1.Container{
		Name: nm, Image: cfg.RendererImage, ImagePullPolicy: cfg.PullPolicy,
		Command: []string{"instantxr"}, Args: args, VolumeMounts: mounts, Resources: res,
		TerminationMessagePath: ReportPath, TerminationMessagePolicy: corev1.TerminationMessageFallbackToLogsOnError,
		SecurityContext: securityOf(cfg),
		Env:             []corev1.EnvVar{{Name: "HOME", Value: "/tmp"}}, // caches (torch, matplotlib) go to the emptyDir
	}
}

func trainArgs(b v1.TrainingBudget) []string {
	var a []string
	if b.Steps != nil {
		a = append(a, "--steps", strconv.FormatInt(*b.Steps, 10))
	} else {
		a = append(a, "--steps", "10000000") // bounded by time or quality instead
	}
	if b.Duration != nil {
		a = append(a, "--seconds", strconv.FormatFloat(b.Duration.Seconds(), 'f', -1, 64))
	}
	if b.TargetPSNR != nil {
		a = append(a, "--target-psnr", strconv.FormatFloat(*b.TargetPSNR, 'f', -1, 64))
	}
	if b.Sampler != "" {
		a = append(a, "--sampler", b.Sampler)
	}
	return a
}

// alignArgs are `instantxr align`'s flags for a spec.alignment; none resets it to what reconstruct found.
func alignArgs(a *v1.Alignment) []string {
	if a == nil {
		return nil
	}
	f := func(v float64) string { return strconv.FormatFloat(v, 'g', -1, 64) }
	var out []string
	if a.CameraHeight != nil {
		out = append(out, "--camera-height", f(*a.CameraHeight))
	}
	if a.MetresPerUnit != nil {
		out = append(out, "--metres-per-unit", f(*a.MetresPerUnit))
	}
	if len(a.Translation) == 3 {
		out = append(out, "--translation", f(a.Translation[0]), f(a.Translation[1]), f(a.Translation[2]))
	}
	if a.Yaw != nil {
		out = append(out, "--yaw", f(*a.Yaw))
	}
	return out
}

// Report is what a stage's command wrote to its termination message.
type Report struct {
	Registered int32   `json:"registered,omitempty"`
	Steps      int64   `json:"steps,omitempty"`
	PSNR       float64 `json:"val_psnr,omitempty"`
	Seconds    float64 `json:"train_seconds,omitempty"`
	Skipped    bool    `json:"skipped,omitempty"`
}

// ParseReport reads a termination message; an empty or non-JSON one (a crash's last log lines) gives ok false.
func ParseReport(msg string) (Report, bool) {
	var r Report
	if err := json.Unmarshal([]byte(msg), &r); err != nil {
		return Report{}, false
	}
	return r, true
}

// Describe is a short account of a stage for events and conditions.
func Describe(st Stage) string { return fmt.Sprintf("%s (inputs %s)", st.Name, short(st.Hash)) }

// SceneDirOf is the folder, as mounted, of an artifact URI pvc://CLAIM/FOLDER.
func SceneDirOf(artifact string) string { return path.Join(DataMount, path.Base(artifact)) }
