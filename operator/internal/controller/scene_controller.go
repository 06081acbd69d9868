package controller

import (
	"context"
	"fmt"

	batchv1 "k8s.io/api/batch/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	"k8s.io/apimachinery/pkg/api/meta"
	"k8s.io/apimachinery/pkg/runtime"
	"k8s.io/client-go/tools/events"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/controller/controllerutil"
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
}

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
	if err := apply(ctx, r.Client, r.Scheme, &s, objects.DataPVC(&s, r.Config)); err != nil {
		return ctrl.Result{}, fmt.Errorf("scene volume: %w", err)
	}
	if r.Config.NetworkPolicies {
		if err := apply(ctx, r.Client, r.Scheme, &s, objects.SceneNetworkPolicy(&s, r.Config)); err != nil {
			return ctrl.Result{}, fmt.Errorf("scene network policy: %w", err)
		}
	}
	plan := objects.Plan(&s)
	st := &s.Status
	gen := s.Generation
	done := true
	for i, stage := range plan {
		c := stageCondition[stage.Name]
		rec := findStage(st.Stages, stage.Name)
		if rec != nil && rec.InputHash == stage.Hash && rec.Done {
			continue // these inputs were processed already: skip
		}
		done = false
		invalidateFrom(st, plan, i, gen)
		if stage.Skip {
			reason := map[string]string{objects.StageReconstruct: "PosesGiven", objects.StageAssets: "NoAssets"}[stage.Name]
			setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Done: true, Skipped: true})
			setCondition(&st.Conditions, gen, c.cond, true, reason, "not needed: "+objects.Describe(stage))
			done = true
			continue
		}
		result, err := r.runStage(ctx, &s, plan, i)
		if err != nil || result != nil {
			return r.finish(ctx, &s, before, result, err)
		}
		done = true
	}
	if done {
		st.Phase = v1.PhaseReady
		st.Artifact = objects.ArtifactURI(&s, plan)
		meta.RemoveStatusCondition(&st.Conditions, v1.Failed)
		if setCondition(&st.Conditions, gen, v1.Ready, true, "Trained", "the scene artifact is at "+st.Artifact) {
			r.Recorder.Eventf(&s, nil, corev1.EventTypeNormal, "Ready", "Reconcile", "scene ready at %s", st.Artifact)
		}
	}
	return r.finish(ctx, &s, before, nil, nil)
}

// runStage makes progress on one stage; nil result and error means the stage is done.
func (r *SceneReconciler) runStage(ctx context.Context, s *v1.Scene, plan []objects.Stage, i int) (*ctrl.Result, error) {
	stage, st, gen := plan[i], &s.Status, s.Generation
	c := stageCondition[stage.Name]
	var job batchv1.Job
	err := r.Get(ctx, client.ObjectKey{Namespace: s.Namespace, Name: objects.JobName(s, stage)}, &job)
	if apierrors.IsNotFound(err) {
		job := objects.StageJob(s, plan, i, r.Config)
		if err := controllerutil.SetControllerReference(s, job, r.Scheme); err != nil {
			return nil, err
		}
		if err := r.Create(ctx, job); err != nil && !apierrors.IsAlreadyExists(err) {
			return nil, fmt.Errorf("%s job: %w", stage.Name, err)
		}
		setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Job: job.Name})
		st.Phase = c.phase
		meta.RemoveStatusCondition(&st.Conditions, v1.Failed) // new inputs: an earlier failure no longer holds
		setCondition(&st.Conditions, gen, c.cond, false, "Running", "job "+job.Name+" started")
		setCondition(&st.Conditions, gen, v1.Ready, false, "Building", "running "+stage.Name)
		stageJobs.WithLabelValues(stage.Name, "started").Inc()
		r.Recorder.Eventf(s, job, corev1.EventTypeNormal, "StageStarted", "CreateJob", "%s: job %s",
			objects.Describe(stage), job.Name)
		return &ctrl.Result{}, nil
	}
	if err != nil {
		return nil, err
	}
	setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Job: job.Name})
	switch jobState(&job) {
	case batchv1.JobComplete:
		report, _ := r.report(ctx, &job, true)
		applyReport(st, stage.Name, report)
		setStage(st, v1.StageStatus{Name: stage.Name, InputHash: stage.Hash, Job: job.Name, Done: true,
			Skipped: report.Skipped})
		setCondition(&st.Conditions, gen, c.cond, true, "Succeeded", "job "+job.Name+" succeeded")
		stageJobs.WithLabelValues(stage.Name, "succeeded").Inc()
		r.Recorder.Eventf(s, &job, corev1.EventTypeNormal, "StageSucceeded", "Reconcile", "%s", objects.Describe(stage))
		return nil, nil
	case batchv1.JobFailed:
		why := r.failure(ctx, &job)
		st.Phase = v1.PhaseFailed
		setCondition(&st.Conditions, gen, c.cond, false, "Failed", why)
		setCondition(&st.Conditions, gen, v1.Ready, false, "StageFailed", stage.Name+" failed")
		if setCondition(&st.Conditions, gen, v1.Failed, true, stageReason(stage.Name), why) {
			stageJobs.WithLabelValues(stage.Name, "failed").Inc()
			r.Recorder.Eventf(s, &job, corev1.EventTypeWarning, "StageFailed", "Reconcile", "%s: %s",
				objects.Describe(stage), why)
		}
		return &ctrl.Result{}, nil // terminal until the spec changes (new inputs, new job)
	default:
		st.Phase = c.phase
		setCondition(&st.Conditions, gen, c.cond, false, "Running", "job "+job.Name+" running")
		setCondition(&st.Conditions, gen, v1.Ready, false, "Building", "running "+stage.Name)
		return &ctrl.Result{}, nil // the Job's changes wake us
	}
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

// failure says why a stage's Job failed: its container's last words, else the Job's own reason.
func (r *SceneReconciler) failure(ctx context.Context, job *batchv1.Job) string {
	if _, msg := r.report(ctx, job, false); msg != "" {
		return truncate(msg, 1024)
	}
	for _, c := range job.Status.Conditions {
		if c.Type == batchv1.JobFailed && c.Status == corev1.ConditionTrue {
			return fmt.Sprintf("%s: %s", c.Reason, c.Message)
		}
	}
	return "job failed"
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
		if cond := meta.FindStatusCondition(st.Conditions, c.cond); cond == nil || cond.Status != "False" {
			setCondition(&st.Conditions, gen, c.cond, false, "Waiting", "waiting for "+plan[i].Name)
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
		Owns(&corev1.PersistentVolumeClaim{}).
		Owns(&networkingv1.NetworkPolicy{}).
		Named("scene").
		WithOptions(controllerOptions()).
		Complete(r)
}
