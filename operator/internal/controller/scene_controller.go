package controller

import (
	"context"
	"fmt"
	"math"
	"time"

	appsv1 "k8s.io/api/apps/v1"
	batchv1 "k8s.io/api/batch/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/runtime"
	"k8s.io/client-go/tools/events"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/handler"
	logf "sigs.k8s.io/controller-runtime/pkg/log"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

// SceneReconciler turns a Scene into its volume and one Job per stage: fetch -> reconstruct -> train -> assets.
type SceneReconciler struct {
	client.Client
	Scheme   *runtime.Scheme
	Recorder events.EventRecorder
	Config   objects.Config
	// Progress reads a running train pod's progress (nil: none is read), every ProgressEvery (default 10 s).
	Progress      ProgressReader
	ProgressEvery time.Duration
	Now           func() time.Time
}

// sceneConditions start Unknown, until a reconcile knows better.
var sceneConditions = []string{v1.PhotosReady, v1.PosesReady, v1.Trained, v1.AssetsReady, v1.Ready}

// stageCondition is the condition each stage makes true, and the phase while it runs.
var stageCondition = map[string]struct{ cond, phase string }{
	objects.StageFetch:       {v1.PhotosReady, v1.PhaseFetching},
	objects.StageReconstruct: {v1.PosesReady, v1.PhaseReconstructing},
	objects.StageTrain:       {v1.Trained, v1.PhaseTraining},
	objects.StageAssets:      {v1.AssetsReady, v1.PhasePlacingAssets},
}

// +kubebuilder:rbac:groups=instantxr.dev,resources=scenes,verbs=get;list;watch
// +kubebuilder:rbac:groups=instantxr.dev,resources=scenes/status,verbs=get;update;patch
// +kubebuilder:rbac:groups=batch,resources=jobs,verbs=get;list;watch;create;patch;delete
// +kubebuilder:rbac:groups=apps,resources=replicasets,verbs=get;list;watch;create;patch;delete
// +kubebuilder:rbac:groups="",resources=secrets,verbs=get;list;watch;create
// +kubebuilder:rbac:groups="",resources=pods,verbs=get;list;watch
// +kubebuilder:rbac:groups="",resources=persistentvolumeclaims,verbs=get;list;watch;create;patch
// +kubebuilder:rbac:groups=events.k8s.io,resources=events,verbs=create;patch
// +kubebuilder:rbac:groups=networking.k8s.io,resources=networkpolicies,verbs=get;list;watch;create;patch

func (r *SceneReconciler) Reconcile(ctx context.Context, req ctrl.Request) (ctrl.Result, error) {
	var s v1.Scene
	if err := r.Get(ctx, req.NamespacedName, &s); err != nil {
		return ctrl.Result{}, client.IgnoreNotFound(err)
	}
	if !s.DeletionTimestamp.IsZero() {
		return ctrl.Result{}, nil // being deleted: the garbage collector removes what it owns; start nothing new
	}
	before := s.Status.DeepCopy()
	initConditions(&s.Status.Conditions, s.Generation, sceneConditions...)
	if err := r.ensureVolume(ctx, &s); err != nil {
		return ctrl.Result{}, err
	}
	plan := objects.Plan(&s)
	for i := range plan {
		if r.stageDone(&s, plan, i) {
			continue
		}
		result, err := r.runStage(ctx, &s, plan, i)
		if err != nil || result != nil {
			if err == nil {
				err = r.ensurePool(ctx, &s) // a scene being rebuilt keeps no warm renderers of its old artifact
			}
			return r.finish(ctx, &s, before, result, err)
		}
	}
	r.markReady(&s, plan)
	return r.finish(ctx, &s, before, nil, r.ensurePool(ctx, &s))
}

// ensureVolume applies the Scene's volume (and its Jobs' network policy).
func (r *SceneReconciler) ensureVolume(ctx context.Context, s *v1.Scene) error {
	if err := apply(ctx, r.Client, r.Scheme, s, objects.DataPVC(s, r.Config)); err != nil {
		return fmt.Errorf("scene volume: %w", err)
	}
	if r.Config.NetworkPolicies {
		if err := apply(ctx, r.Client, r.Scheme, s, objects.SceneNetworkPolicy(s, r.Config)); err != nil {
			return fmt.Errorf("scene network policy: %w", err)
		}
	}
	return nil
}

// stageDone says whether stage i is done for its current inputs, marking a stage with nothing to do as such;
// a stage to run invalidates everything after it.
func (r *SceneReconciler) stageDone(s *v1.Scene, plan []objects.Stage, i int) bool {
	st, stage, gen := &s.Status, plan[i], s.Generation
	if rec := findStage(st.Stages, stage.Name); rec != nil && rec.InputHash == stage.Hash && rec.Done {
		return true // these inputs were processed already: skip
	}
	invalidateFrom(st, plan, i, gen)
	if !stage.Skip {
		return false
	}
	reason := map[string]string{objects.StageReconstruct: "PosesGiven", objects.StageAssets: "NoAssets"}[stage.Name]
	setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Done: true, Skipped: true})
	setCondition(&st.Conditions, gen, stageCondition[stage.Name].cond, true, reason, "not needed: "+objects.Describe(stage))
	return true
}

// markReady: every stage is done; the artifact is where the last one left it.
func (r *SceneReconciler) markReady(s *v1.Scene, plan []objects.Stage) {
	st := &s.Status
	st.Phase, st.Job, st.Progress = v1.PhaseReady, "", nil
	st.Artifact = objects.ArtifactURI(s, plan)
	meta.RemoveStatusCondition(&st.Conditions, v1.Failed)
	if setCondition(&st.Conditions, s.Generation, v1.Ready, true, "Trained", "the scene artifact is at "+st.Artifact) {
		emit(r.Recorder, s, nil, false, ReasonSceneReady, "Reconcile", "scene ready at %s", st.Artifact)
	}
}

// runStage makes progress on one stage; nil result and error means the stage is done.
func (r *SceneReconciler) runStage(ctx context.Context, s *v1.Scene, plan []objects.Stage, i int) (*ctrl.Result, error) {
	stage := plan[i]
	var job batchv1.Job
	err := r.Get(ctx, client.ObjectKey{Namespace: s.Namespace, Name: objects.JobName(s, stage)}, &job)
	if apierrors.IsNotFound(err) {
		return r.startStage(ctx, s, plan, i)
	}
	if err != nil {
		return nil, err
	}
	setStage(&s.Status, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Job: job.Name})
	switch jobState(&job) {
	case batchv1.JobComplete:
		if _, msg := r.report(ctx, &job, true); msg == "" && r.reportMayCome(&job) {
			return &ctrl.Result{RequeueAfter: time.Second}, nil // its pod's last status is not in the cache yet
		}
		r.stageSucceeded(ctx, s, stage, &job)
		return nil, nil
	case batchv1.JobFailed:
		r.stageFailed(ctx, s, stage, &job)
		return &ctrl.Result{}, nil // terminal until the spec changes (new inputs, new job)
	}
	return r.watchStage(ctx, s, stage, &job)
}

// startStage creates the stage's Job.
func (r *SceneReconciler) startStage(ctx context.Context, s *v1.Scene, plan []objects.Stage, i int) (*ctrl.Result, error) {
	stage, st, gen := plan[i], &s.Status, s.Generation
	job := objects.StageJob(s, plan, i, r.Config)
	if err := create(ctx, r.Client, r.Scheme, s, job); err != nil {
		return nil, fmt.Errorf("%s job: %w", stage.Name, err)
	}
	setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Job: job.Name})
	st.Phase, st.Job, st.Progress = stageCondition[stage.Name].phase, job.Name, nil
	meta.RemoveStatusCondition(&st.Conditions, v1.Failed) // new inputs: an earlier failure no longer holds
	setCondition(&st.Conditions, gen, stageCondition[stage.Name].cond, false, "Running", "job "+job.Name+" started")
	setCondition(&st.Conditions, gen, v1.Ready, false, "Building", "running "+stage.Name)
	stageJobs.WithLabelValues(stage.Name, "started").Inc()
	emit(r.Recorder, s, job, false, ReasonStageStarted, "CreateJob", "%s: job %s", objects.Describe(stage), job.Name)
	return &ctrl.Result{}, nil
}

// reportMayCome: a Job that completed moments ago may be seen before its pod's final status is (two
// informers); its report is waited for a little, then done without.
func (r *SceneReconciler) reportMayCome(job *batchv1.Job) bool {
	t := job.Status.CompletionTime
	return t != nil && r.now().Sub(t.Time) < 30*time.Second
}

func (r *SceneReconciler) stageSucceeded(ctx context.Context, s *v1.Scene, stage objects.Stage, job *batchv1.Job) {
	st := &s.Status
	report, _ := r.report(ctx, job, true)
	applyReport(st, stage.Name, report)
	setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Job: job.Name, Done: true,
		Skipped: report.Skipped})
	st.Job, st.Progress = "", nil
	setCondition(&st.Conditions, s.Generation, stageCondition[stage.Name].cond, true, "Succeeded",
		"job "+job.Name+" succeeded")
	stageJobs.WithLabelValues(stage.Name, "succeeded").Inc()
	emit(r.Recorder, s, job, false, ReasonStageSucceeded, "Reconcile", "%s", objects.Describe(stage))
}

func (r *SceneReconciler) stageFailed(ctx context.Context, s *v1.Scene, stage objects.Stage, job *batchv1.Job) {
	st, gen := &s.Status, s.Generation
	reason, why := r.failure(ctx, job)
	st.Phase, st.Job, st.Progress = v1.PhaseFailed, "", nil
	setCondition(&st.Conditions, gen, stageCondition[stage.Name].cond, false, reason, why)
	setCondition(&st.Conditions, gen, v1.Ready, false, "StageFailed", stage.Name+" failed: "+reason)
	if setCondition(&st.Conditions, gen, v1.Failed, true, stageReason(stage.Name), why) {
		stageJobs.WithLabelValues(stage.Name, "failed").Inc()
		emit(r.Recorder, s, job, true, ReasonStageFailed, "Reconcile", "%s: %s", objects.Describe(stage), why)
	}
}

// watchStage follows a running stage: its pod's trouble, if any, in the condition and phase; else, for
// training, its progress (and a look again in ProgressEvery).
func (r *SceneReconciler) watchStage(ctx context.Context, s *v1.Scene, stage objects.Stage, job *batchv1.Job) (*ctrl.Result, error) {
	st, gen, c := &s.Status, s.Generation, stageCondition[stage.Name]
	st.Job = job.Name
	setCondition(&st.Conditions, gen, v1.Ready, false, "Building", "running "+stage.Name)
	pods, err := r.jobPods(ctx, job)
	if err != nil {
		return nil, err
	}
	if t := podTrouble(pods); t != nil {
		st.Phase = c.phase + ": " + t.Reason
		if t.Pending {
			st.Phase = "Pending: " + t.Reason
		}
		if setCondition(&st.Conditions, gen, c.cond, false, t.Reason, t.Message) {
			emit(r.Recorder, s, job, true, ReasonStageTrouble, "Reconcile", "%s: %s", objects.Describe(stage), t.Message)
		}
		return &ctrl.Result{}, nil // the pod's changes wake us
	}
	st.Phase = c.phase
	setCondition(&st.Conditions, gen, c.cond, false, "Running", "job "+job.Name+" running")
	if stage.Name != objects.StageTrain || r.Progress == nil {
		return &ctrl.Result{}, nil // the Job's changes wake us
	}
	r.readProgress(ctx, s, pods)
	return &ctrl.Result{RequeueAfter: r.progressEvery()}, nil
}

// readProgress asks the running train pod how far it is, at most about every progressEvery (pod events wake
// the reconciler more often than that).
func (r *SceneReconciler) readProgress(ctx context.Context, s *v1.Scene, pods []corev1.Pod) {
	now := r.now()
	if p := s.Status.Progress; p != nil && now.Sub(p.Updated.Time) < r.progressEvery()*9/10 {
		return
	}
	for i := range pods {
		if pods[i].Status.Phase != corev1.PodRunning {
			continue
		}
		pr, err := r.Progress.Progress(ctx, &pods[i])
		if err != nil {
			logf.FromContext(ctx).V(1).Info("training progress unavailable", "pod", pods[i].Name, "error", err.Error())
			return
		}
		s.Status.Progress = progressStatus(s, pr, now)
		return
	}
}

func progressStatus(s *v1.Scene, pr Progress, now time.Time) *v1.TrainingProgress {
	out := &v1.TrainingProgress{Step: pr.Step, ElapsedSeconds: int64(pr.Seconds), SecondsLeft: int64(pr.SecondsLeft),
		Updated: metav1.Time{Time: now}}
	if s.Spec.Training.Steps != nil { // else the step count is not the budget
		out.Steps = pr.Steps
	}
	if pr.PSNR != nil {
		out.PSNR = math.Round(*pr.PSNR*100) / 100
	}
	return out
}

func (r *SceneReconciler) jobPods(ctx context.Context, job *batchv1.Job) ([]corev1.Pod, error) {
	var pods corev1.PodList
	if err := r.List(ctx, &pods, client.InNamespace(job.Namespace),
		client.MatchingLabels{batchv1.JobNameLabel: job.Name}); err != nil {
		return nil, err
	}
	return pods.Items, nil
}

func (r *SceneReconciler) progressEvery() time.Duration {
	if r.ProgressEvery > 0 {
		return r.ProgressEvery
	}
	return 10 * time.Second
}

func (r *SceneReconciler) now() time.Time {
	if r.Now != nil {
		return r.Now()
	}
	return time.Now()
}

func (r *SceneReconciler) finish(ctx context.Context, s *v1.Scene, before *v1.SceneStatus, res *ctrl.Result,
	err error) (ctrl.Result, error) {
	s.Status.ObservedGeneration = s.Generation
	if err != nil {
		logf.FromContext(ctx).Error(err, "reconcile")
	}
	if res == nil {
		res = &ctrl.Result{}
	}
	return writeStatus(ctx, r.Client, s, before, &s.Status, *res, err)
}

func stageReason(stage string) string {
	return map[string]string{objects.StageFetch: "FetchFailed", objects.StageReconstruct: "ReconstructFailed",
		objects.StageTrain: "TrainingFailed", objects.StageAssets: "AssetsFailed"}[stage]
}

func jobState(j *batchv1.Job) batchv1.JobConditionType {
	for _, c := range j.Status.Conditions {
		if c.Status == corev1.ConditionTrue && (c.Type == batchv1.JobComplete || c.Type == batchv1.JobFailed) {
			return c.Type
		}
	}
	return ""
}

// report reads the one-line JSON the stage's command left as its container's termination message.
func (r *SceneReconciler) report(ctx context.Context, job *batchv1.Job, succeeded bool) (objects.Report, string) {
	var pods corev1.PodList
	if err := r.List(ctx, &pods, client.InNamespace(job.Namespace),
		client.MatchingLabels{batchv1.JobNameLabel: job.Name}); err != nil {
		return objects.Report{}, ""
	}
	var latest *corev1.ContainerStateTerminated
	for _, p := range pods.Items {
		for _, cs := range p.Status.ContainerStatuses {
			t := cs.State.Terminated
			if t == nil || (t.ExitCode == 0) != succeeded {
				continue
			}
			if latest == nil || t.FinishedAt.After(latest.FinishedAt.Time) {
				latest = t
			}
		}
	}
	if latest == nil {
		return objects.Report{}, ""
	}
	rep, _ := objects.ParseReport(latest.Message)
	return rep, latest.Message
}

// failure says why a stage's Job failed, as a condition reason and message: past its deadline, its pod
// OOMKilled, else its container's last words, else the Job's own reason.
func (r *SceneReconciler) failure(ctx context.Context, job *batchv1.Job) (string, string) {
	for _, c := range job.Status.Conditions {
		if c.Type == batchv1.JobFailed && c.Status == corev1.ConditionTrue && c.Reason == batchv1.JobReasonDeadlineExceeded {
			limit := ""
			if d := job.Spec.ActiveDeadlineSeconds; d != nil {
				limit = fmt.Sprintf(" of %s", time.Duration(*d)*time.Second)
			}
			return "DeadlineExceeded", fmt.Sprintf("job %s ran past its deadline%s (spec.training.deadline)", job.Name, limit)
		}
	}
	if pods, err := r.jobPods(ctx, job); err == nil {
		if t := podTrouble(pods); t != nil && t.Reason == "OOMKilled" {
			return t.Reason, t.Message
		}
	}
	if _, msg := r.report(ctx, job, false); msg != "" {
		return "Failed", truncate(msg, 1024)
	}
	for _, c := range job.Status.Conditions {
		if c.Type == batchv1.JobFailed && c.Status == corev1.ConditionTrue {
			return "Failed", fmt.Sprintf("%s: %s", c.Reason, c.Message)
		}
	}
	return "Failed", "job failed"
}

func applyReport(st *v1.SceneStatus, stage string, rep objects.Report) {
	if st.Metrics == nil {
		st.Metrics = &v1.SceneMetrics{}
	}
	switch stage {
	case objects.StageReconstruct:
		st.Metrics.RegisteredImages = rep.Registered
	case objects.StageTrain:
		if rep.Registered > 0 { // photos with their own poses: no reconstruct stage reported the count
			st.Metrics.RegisteredImages = rep.Registered
		}
		st.Metrics.PSNR, st.Metrics.Steps, st.Metrics.TrainingSeconds = rep.PSNR, rep.Steps, rep.Seconds
	}
}

// invalidateFrom marks stage i and everything after it as not (yet) done for the current inputs.
func invalidateFrom(st *v1.SceneStatus, plan []objects.Stage, i int, gen int64) {
	for _, later := range plan[i+1:] {
		c := stageCondition[later.Name]
		if cond := meta.FindStatusCondition(st.Conditions, c.cond); cond == nil || cond.Status == metav1.ConditionTrue {
			setUnknown(&st.Conditions, gen, c.cond, "Waiting", "waiting for "+plan[i].Name)
		}
	}
	st.Artifact = ""
}

func findStage(stages []v1.StageStatus, name string) *v1.StageStatus {
	for i := range stages {
		if stages[i].Name == name {
			return &stages[i]
		}
	}
	return nil
}

func setStage(st *v1.SceneStatus, s v1.StageStatus) {
	if rec := findStage(st.Stages, s.Name); rec != nil {
		*rec = s
		return
	}
	st.Stages = append(st.Stages, s)
}

func truncate(s string, n int) string {
	if len(s) > n {
		return s[len(s)-n:] // the end of a log says most
	}
	return s
}

// SetupWithManager watches Scenes and what they own.
func (r *SceneReconciler) SetupWithManager(mgr ctrl.Manager) error {
	return ctrl.NewControllerManagedBy(mgr).
		For(&v1.Scene{}).
		Owns(&batchv1.Job{}).
		Owns(&appsv1.ReplicaSet{}). // its warm renderers' readiness
		// a stage's pod in trouble (unschedulable, image, memory) is seen at once, not when the Job gives up
		Watches(&corev1.Pod{}, handler.EnqueueRequestsFromMapFunc(byLabel(objects.LabelScene))).
		Owns(&corev1.PersistentVolumeClaim{}).
		Owns(&networkingv1.NetworkPolicy{}).
		Named("scene").
		WithOptions(controllerOptions()).
		Complete(r)
}
