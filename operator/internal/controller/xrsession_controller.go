package controller

import (
	"context"
	"crypto/rand"
	"encoding/base64"
	"fmt"
	"time"

	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/runtime"
	"k8s.io/apimachinery/pkg/types"
	"k8s.io/client-go/tools/events"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/handler"
	logf "sigs.k8s.io/controller-runtime/pkg/log"
	"sigs.k8s.io/controller-runtime/pkg/reconcile"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

const sceneRefIndex = ".spec.sceneRef"

// XRSessionReconciler runs a session: a token Secret, an encoder Deployment and Service (and Ingress), and a
// renderer Deployment of spec.renderers pods, scaled to zero while nobody watches.
type XRSessionReconciler struct {
	client.Client
	Scheme   *runtime.Scheme
	Recorder events.EventRecorder
	Config   objects.Config
	Probe    ActivityProbe
	// Assigner hands claimed warm renderers to their session (nil: the pool is not used).
	Assigner Assigner
	Now      func() time.Time
	// PollInterval is how often a running session's encoder is asked who is watching.
	PollInterval time.Duration
}

// +kubebuilder:rbac:groups=instantxr.dev,resources=xrsessions,verbs=get;list;watch
// +kubebuilder:rbac:groups=instantxr.dev,resources=xrsessions/status,verbs=get;update;patch
// +kubebuilder:rbac:groups=instantxr.dev,resources=scenes,verbs=get;list;watch
// +kubebuilder:rbac:groups="",resources=configmaps,verbs=create;patch
// +kubebuilder:rbac:groups=apps,resources=deployments,verbs=get;list;watch;create;patch;delete
// Pods: a session claims a Scene's warm renderer by relabelling it, and deletes the ones it is done with.
// +kubebuilder:rbac:groups="",resources=pods,verbs=get;list;watch;patch;delete
// +kubebuilder:rbac:groups="",resources=services,verbs=get;list;watch;create;patch;delete
// Secrets: no delete (the garbage collector removes a session's with it), and the cache holds only the
// operator's own (CacheOptions), so a cluster's other Secrets never sit in its memory.
// +kubebuilder:rbac:groups="",resources=secrets,verbs=get;list;watch;create;patch
// +kubebuilder:rbac:groups=networking.k8s.io,resources=ingresses,verbs=get;list;watch;create;patch;delete
// +kubebuilder:rbac:groups=networking.k8s.io,resources=networkpolicies,verbs=get;list;watch;create;patch
// +kubebuilder:rbac:groups=events.k8s.io,resources=events,verbs=create;patch

// sessionConditions start Unknown, until a reconcile knows better.
var sessionConditions = []string{v1.SceneReady, v1.EncoderReady, v1.RenderersReady, v1.Reachable, v1.Ready}

// Reconcile takes one step: the scene it streams, its token, its encoder, who watches, its renderers, how
// it is reached, and the phase all that adds up to.
func (r *XRSessionReconciler) Reconcile(ctx context.Context, req ctrl.Request) (ctrl.Result, error) {
	var x v1.XRSession
	if err := r.Get(ctx, req.NamespacedName, &x); err != nil || !x.DeletionTimestamp.IsZero() {
		forget(req.Namespace, req.Name) // deleted, or being deleted: its pods and services go with it
		return ctrl.Result{}, client.IgnoreNotFound(err)
	}
	before := x.Status.DeepCopy()
	st := &x.Status
	if st.Phase == v1.PhaseEnded {
		return ctrl.Result{}, nil // an ended session stays ended (delete it, or make a new one)
	}
	initConditions(&st.Conditions, x.Generation, sessionConditions...)
	if !r.hostKnown(&x) {
		return r.finish(ctx, &x, before, ctrl.Result{}, nil)
	}
	scene, err := r.readyScene(ctx, &x)
	if err != nil || scene == nil {
		return r.finish(ctx, &x, before, ctrl.Result{}, err) // the Scene's changes wake us
	}
	if err := r.ensureSecret(ctx, &x); err != nil {
		return ctrl.Result{}, err
	}
	trouble, err := r.podTrouble(ctx, &x)
	if err != nil {
		return ctrl.Result{}, err
	}
	encReady, err := r.ensureEncoder(ctx, &x, trouble[v1.EncoderReady])
	if err != nil {
		return ctrl.Result{}, err
	}
	idle, timeout, load := r.probeActivity(ctx, &x, encReady)
	if idle && x.Spec.OnIdle == "End" {
		return r.end(ctx, &x, before, timeout)
	}
	replicas := r.wantedRenderers(&x, idle, load)
	rendReady, err := r.ensureRenderers(ctx, &x, scene, replicas, trouble[v1.RenderersReady])
	if err != nil {
		return ctrl.Result{}, err
	}
	r.setReachable(&x)
	r.setPhase(&x, encReady, rendReady, idle, replicas, timeout, firstTrouble(trouble))
	return r.finish(ctx, &x, before, ctrl.Result{RequeueAfter: r.poll()}, nil)
}

// hostKnown: a session asking for an Ingress must have a host for it (its own, or the operator's domain).
func (r *XRSessionReconciler) hostKnown(x *v1.XRSession) bool {
	if x.Spec.Ingress == nil || objects.IngressHost(x, r.Config) != "" {
		return true
	}
	x.Status.Phase = v1.PhaseStarting
	setCondition(&x.Status.Conditions, x.Generation, v1.Ready, false, "NoIngressHost", "spec.ingress gives no host "+
		"and the operator has no ingress domain to name one (the chart's ingress.domain): give spec.ingress.host")
	return false
}

// readyScene is the session's Scene once it is Ready; nil (and the session waiting) before.
func (r *XRSessionReconciler) readyScene(ctx context.Context, x *v1.XRSession) (*v1.Scene, error) {
	st, gen := &x.Status, x.Generation
	var scene v1.Scene
	err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: x.Spec.SceneRef}, &scene)
	if err != nil && !apierrors.IsNotFound(err) {
		return nil, err
	}
	if err != nil || !meta.IsStatusConditionTrue(scene.Status.Conditions, v1.Ready) {
		msg := fmt.Sprintf("scene %q is not Ready yet", x.Spec.SceneRef)
		if err != nil {
			msg = fmt.Sprintf("scene %q does not exist", x.Spec.SceneRef)
		}
		st.Phase = v1.PhaseWaitingForScene
		setCondition(&st.Conditions, gen, v1.SceneReady, false, "SceneNotReady", msg)
		setCondition(&st.Conditions, gen, v1.Ready, false, "WaitingForScene", msg)
		return nil, nil
	}
	if setCondition(&st.Conditions, gen, v1.SceneReady, true, "SceneReady", "scene artifact "+scene.Status.Artifact) {
		r.event(x, ReasonSessionSceneReady, "scene %s is ready: starting the session", scene.Name)
	}
	return &scene, nil
}

// ensureEncoder applies the encoder (its shape ConfigMap, Deployment, Service, Ingress and the session's
// network policies) and says whether it is ready.
func (r *XRSessionReconciler) ensureEncoder(ctx context.Context, x *v1.XRSession, trouble *Trouble) (bool, error) {
	objs := []client.Object{objects.EncoderDeployment(x, r.Config), objects.EncoderService(x)}
	if r.Config.NetworkPolicies {
		for _, np := range objects.NetworkPolicies(x, r.Config) {
			objs = append(objs, np)
		}
	}
	for _, obj := range objs {
		if err := apply(ctx, r.Client, r.Scheme, x, obj); err != nil {
			return false, err
		}
	}
	if err := r.ensureIngress(ctx, x); err != nil {
		return false, err
	}
	var enc appsv1.Deployment
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.EncoderName(x)}, &enc); err != nil {
		return false, err
	}
	ready := enc.Status.ReadyReplicas > 0
	r.readiness(x, v1.EncoderReady, ready, fmt.Sprintf("%d of 1 encoder pods ready", enc.Status.ReadyReplicas), trouble)
	return ready, nil
}

// probeActivity asks the encoder who is watching and how fast the stream goes: a client keeps the session
// warm; none for idleTimeout and the session is idle.
func (r *XRSessionReconciler) probeActivity(ctx context.Context, x *v1.XRSession, encReady bool) (bool, time.Duration, Load) {
	st, now := &x.Status, r.now()
	if st.LastActive == nil {
		st.LastActive = &metav1.Time{Time: now}
	}
	var load Load
	if encReady {
		if a, err := r.Probe.Activity(ctx, x); err != nil {
			logf.FromContext(ctx).V(1).Info("encoder status unavailable", "error", err.Error())
		} else {
			st.Clients = a.Clients
			if a.Clients > 0 {
				st.LastActive = &metav1.Time{Time: now}
			}
			load = Load{DeliveredFPS: a.DeliveredFPS, FrameWorkMs: a.FrameWorkMs, Renderers: a.Renderers}
			st.DeliveredFPS, st.FrameWorkMs = a.DeliveredFPS, a.FrameWorkMs
		}
	}
	timeout := 5 * time.Minute
	if x.Spec.IdleTimeout != nil {
		timeout = x.Spec.IdleTimeout.Duration
	}
	sessionClients.WithLabelValues(x.Namespace, x.Name).Set(float64(st.Clients))
	return st.Clients == 0 && now.Sub(st.LastActive.Time) > timeout, timeout, load
}

// wantedRenderers is how many renderers the session runs now: none while idle, else spec.renderers, or
// the autoscaler's choice from the encoder's load.
func (r *XRSessionReconciler) wantedRenderers(x *v1.XRSession, idle bool, load Load) int32 {
	st, a := &x.Status, x.Spec.Autoscale
	switch {
	case idle:
		st.Renderers = 0
	case a == nil:
		st.Renderers = x.Spec.Renderers
		meta.RemoveStatusCondition(&st.Conditions, v1.ScalingLimited)
	default:
		d := decide(*a, x.Spec.FPS, st.Renderers, load, timeOf(st.LastScaled), timeOf(st.FewerSince), r.now())
		if d.Changed {
			r.event(x, ReasonScaled, "%d -> %d renderers: %s", st.Renderers, d.Renderers, d.Reason)
			st.Renderers, st.LastScaled = d.Renderers, &metav1.Time{Time: r.now()}
		}
		st.FewerSince = nil
		if !d.FewerSince.IsZero() {
			st.FewerSince = &metav1.Time{Time: d.FewerSince}
		}
		limited := d.Needed > a.MaxRenderers
		msg := d.Reason
		if limited && load.FrameWorkMs > 0 {
			msg = fmt.Sprintf("%s; maxRenderers %d make at most %.1f fps", d.Reason, a.MaxRenderers,
				float64(a.MaxRenderers)*1000/load.FrameWorkMs)
		}
		setCondition(&st.Conditions, x.Generation, v1.ScalingLimited, limited,
			map[bool]string{true: "MaxRenderers", false: "WithinBounds"}[limited], msg)
	}
	return st.Renderers
}

// ensureRenderers runs replicas renderers (and tells the encoder how many to expect): warm ones claimed from
// the Scene's pool where it has them, the rest from the session's Deployment. It says whether they are all
// ready.
func (r *XRSessionReconciler) ensureRenderers(ctx context.Context, x *v1.XRSession, scene *v1.Scene,
	replicas int32, trouble *Trouble) (bool, error) {
	idle := replicas == 0
	pooled, err := r.sizePooled(ctx, x, scene, replicas)
	if err != nil {
		return false, err
	}
	cold := replicas - int32(len(pooled))
	rd := objects.RendererDeployment(x, scene, objects.SceneDirOf(scene.Status.Artifact), cold, r.Config)
	expected := replicas // what the page says ("N of M renderers"); while idle, what a client brings back
	if idle {
		expected = x.Spec.Renderers
		if a := x.Spec.Autoscale; a != nil {
			expected = max(a.MinRenderers, 1)
		}
	}
	for _, obj := range []client.Object{objects.ShapeConfigMap(x, expected), rd} {
		if err := apply(ctx, r.Client, r.Scheme, x, obj); err != nil {
			return false, err
		}
	}
	var ren appsv1.Deployment
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: rd.Name}, &ren); err != nil {
		return false, err
	}
	readyN := ren.Status.ReadyReplicas + countReady(pooled)
	x.Status.ReadyRenderers = readyN
	sessionRenderers.WithLabelValues(x.Namespace, x.Name, "wanted").Set(float64(replicas))
	sessionRenderers.WithLabelValues(x.Namespace, x.Name, "ready").Set(float64(readyN))
	ready := readyN >= replicas && replicas > 0
	msg := fmt.Sprintf("%d of %d renderer pods ready", readyN, replicas)
	if len(pooled) > 0 {
		msg += fmt.Sprintf(" (%d of them warm from the scene's pool)", len(pooled))
	}
	r.readiness(x, v1.RenderersReady, ready || idle, msg, trouble)
	return ready, nil
}

// sizePooled keeps the session's claimed warm renderers within replicas, and claims warm ones for the
// renderers it gains (never in place of cold ones already running).
func (r *XRSessionReconciler) sizePooled(ctx context.Context, x *v1.XRSession, scene *v1.Scene,
	replicas int32) ([]corev1.Pod, error) {
	all, err := r.pooledRenderers(ctx, x)
	if err != nil || replicas == 0 {
		return r.releasePooled(ctx, all, 0)
	}
	var pooled, stale []corev1.Pod
	for i := range all {
		switch {
		case all[i].Labels[objects.LabelArtifact] != objects.ArtifactID(scene):
			stale = append(stale, all[i]) // the scene was retrained: one session, one model
		case all[i].Annotations[objects.AnnotationAssigned] == "true" || r.assign(ctx, x, scene, &all[i]):
			pooled = append(pooled, all[i])
		}
	}
	if _, err := r.releasePooled(ctx, stale, 0); err != nil {
		return nil, err
	}
	if int32(len(pooled)) >= replicas {
		return r.releasePooled(ctx, pooled, int(replicas))
	}
	running := int32(0)
	var cur appsv1.Deployment
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.RendererName(x)}, &cur); err == nil &&
		cur.Spec.Replicas != nil {
		running = *cur.Spec.Replicas
	}
	claimed, err := r.claimWarm(ctx, x, scene, int(replicas-int32(len(pooled))-running))
	return append(pooled, claimed...), err
}

// podTrouble is the trouble (unschedulable, image, crash loop, memory) of the session's encoder and
// renderer pods, by the condition it belongs in.
func (r *XRSessionReconciler) podTrouble(ctx context.Context, x *v1.XRSession) (map[string]*Trouble, error) {
	var pods corev1.PodList
	if err := r.List(ctx, &pods, client.InNamespace(x.Namespace),
		client.MatchingLabels{objects.LabelSession: x.Name}); err != nil {
		return nil, err
	}
	byComponent := map[string][]corev1.Pod{}
	for _, p := range pods.Items {
		c := p.Labels[objects.LabelComponent]
		byComponent[c] = append(byComponent[c], p)
	}
	return map[string]*Trouble{v1.EncoderReady: podTrouble(byComponent["encoder"]),
		v1.RenderersReady: podTrouble(byComponent["renderer"])}, nil
}

func firstTrouble(t map[string]*Trouble) *Trouble {
	if t[v1.EncoderReady] != nil {
		return t[v1.EncoderReady]
	}
	return t[v1.RenderersReady]
}

// readiness sets a part's condition once a pass: its pods' trouble if they have one (an event when that is
// new), else ready or starting.
func (r *XRSessionReconciler) readiness(x *v1.XRSession, cond string, ok bool, msg string, t *Trouble) {
	if t == nil {
		setCondition(&x.Status.Conditions, x.Generation, cond, ok, map[bool]string{true: "Ready", false: "Starting"}[ok], msg)
		return
	}
	if setCondition(&x.Status.Conditions, x.Generation, cond, false, t.Reason, t.Message) {
		emit(r.Recorder, x, nil, true, ReasonPodTrouble, "Reconcile", "%s: %s", cond, t.Message)
	}
}

// setReachable says how the page is reached: the Ingress's host, or the port-forward command.
func (r *XRSessionReconciler) setReachable(x *v1.XRSession) {
	st := &x.Status
	st.URL, st.TokenSecret = objects.ServiceURL(x, r.Config), objects.TokenSecret(x)
	how := fmt.Sprintf("through Ingress %s: open %s with the token in Secret %s (key url has both)",
		objects.EncoderName(x), st.URL, st.TokenSecret)
	reason := "Ingress"
	if x.Spec.Ingress == nil {
		reason = "PortForward"
		how = fmt.Sprintf("no Ingress: run `%s`, then open %s with the token in Secret %s (key url has both)",
			objects.PortForward(x), st.URL, st.TokenSecret)
	}
	setCondition(&st.Conditions, x.Generation, v1.Reachable, true, reason, how)
}

// setPhase sums the steps up in the phase and the Ready condition.
func (r *XRSessionReconciler) setPhase(x *v1.XRSession, encReady, rendReady, idle bool, replicas int32,
	timeout time.Duration, trouble *Trouble) {
	st, gen := &x.Status, x.Generation
	phase := v1.PhaseStarting
	switch {
	case idle:
		phase = v1.PhaseIdle
		setCondition(&st.Conditions, gen, v1.Ready, true, "Idle",
			fmt.Sprintf("no client for %s: renderers scaled to zero until one connects", timeout))
	case encReady && rendReady:
		phase = v1.PhaseStreaming
		setCondition(&st.Conditions, gen, v1.Ready, true, "Streaming", meta.FindStatusCondition(st.Conditions, v1.Reachable).Message)
	case trouble != nil:
		phase = v1.PhaseStarting + ": " + trouble.Reason
		setCondition(&st.Conditions, gen, v1.Ready, false, trouble.Reason, trouble.Message)
	default:
		setCondition(&st.Conditions, gen, v1.Ready, false, "Starting", "waiting for the encoder and renderers")
	}
	if phase != st.Phase {
		reason, ok := phaseReason[phase]
		if !ok {
			reason = ReasonPhaseStarting
		}
		r.event(x, reason, "%s -> %s (%d of %d renderers ready)", st.Phase, phase, st.ReadyRenderers, replicas)
		st.Phase = phase
	}
}

// end removes the session's pods and services; the XRSession stays, Ended, until deleted.
func (r *XRSessionReconciler) end(ctx context.Context, x *v1.XRSession, before *v1.XRSessionStatus,
	timeout time.Duration) (ctrl.Result, error) {
	ns := x.Namespace
	for _, obj := range []client.Object{
		&appsv1.Deployment{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.RendererName(x)}},
		&appsv1.Deployment{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.EncoderName(x)}},
		&corev1.Service{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.EncoderName(x)}},
		&networkingv1.Ingress{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.EncoderName(x)}},
	} {
		if err := r.Delete(ctx, obj, client.PropagationPolicy(metav1.DeletePropagationBackground)); client.IgnoreNotFound(err) != nil {
			return ctrl.Result{}, err
		}
	}
	if pooled, err := r.pooledRenderers(ctx, x); err != nil {
		return ctrl.Result{}, err
	} else if _, err := r.releasePooled(ctx, pooled, 0); err != nil {
		return ctrl.Result{}, err
	}
	forget(x.Namespace, x.Name)
	st := &x.Status
	st.Phase, st.ReadyRenderers, st.URL = v1.PhaseEnded, 0, ""
	msg := fmt.Sprintf("no client for %s: the session ended", timeout)
	setCondition(&st.Conditions, x.Generation, v1.Ready, false, "Ended", msg)
	r.event(x, ReasonEnded, "%s", msg)
	return r.finish(ctx, x, before, ctrl.Result{}, nil)
}

func (r *XRSessionReconciler) ensureSecret(ctx context.Context, x *v1.XRSession) error {
	var s corev1.Secret
	err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.TokenSecret(x)}, &s)
	if err == nil {
		return r.keepURL(ctx, x, &s)
	}
	if !apierrors.IsNotFound(err) {
		return err
	}
	sec := objects.Secret(x, randomToken(), randomToken(), r.Config)
	if err := create(ctx, r.Client, r.Scheme, x, sec); err != nil {
		return err
	}
	r.event(x, ReasonTokenCreated, "session token in secret %s", sec.Name)
	return nil
}

// keepURL rewrites the Secret's url when the way in changed (an Ingress added or removed); the tokens stay.
func (r *XRSessionReconciler) keepURL(ctx context.Context, x *v1.XRSession, s *corev1.Secret) error {
	url := objects.ServiceURL(x, r.Config) + "?token=" + string(s.Data[objects.KeyToken])
	if string(s.Data[objects.KeyURL]) == url {
		return nil
	}
	patch := client.MergeFrom(s.DeepCopy())
	s.Data[objects.KeyURL] = []byte(url)
	return r.Patch(ctx, s, patch)
}

func (r *XRSessionReconciler) ensureIngress(ctx context.Context, x *v1.XRSession) error {
	if x.Spec.Ingress != nil {
		return apply(ctx, r.Client, r.Scheme, x, objects.Ingress(x, r.Config))
	}
	ing := &networkingv1.Ingress{ObjectMeta: metav1.ObjectMeta{Namespace: x.Namespace, Name: objects.EncoderName(x)}}
	return client.IgnoreNotFound(r.Delete(ctx, ing))
}

func (r *XRSessionReconciler) finish(ctx context.Context, x *v1.XRSession, before *v1.XRSessionStatus,
	res ctrl.Result, err error) (ctrl.Result, error) {
	x.Status.ObservedGeneration = x.Generation
	return writeStatus(ctx, r.Client, x, before, &x.Status, res, err)
}

func (r *XRSessionReconciler) event(x *v1.XRSession, reason Reason, note string, args ...any) {
	emit(r.Recorder, x, nil, false, reason, "Reconcile", note, args...)
}

func (r *XRSessionReconciler) now() time.Time {
	if r.Now != nil {
		return r.Now()
	}
	return time.Now()
}

func timeOf(t *metav1.Time) time.Time {
	if t == nil {
		return time.Time{}
	}
	return t.Time
}

func (r *XRSessionReconciler) poll() time.Duration {
	if r.PollInterval > 0 {
		return r.PollInterval
	}
	return 15 * time.Second
}

// forget drops an ended or deleted session's series.
func forget(ns, name string) {
	sessionRenderers.DeletePartialMatch(map[string]string{"namespace": ns, "session": name})
	sessionClients.DeleteLabelValues(ns, name)
}

func randomToken() string {
	b := make([]byte, 24)
	_, _ = rand.Read(b) // crypto/rand never fails on Linux
	return base64.RawURLEncoding.EncodeToString(b)
}

// SetupWithManager watches sessions, what they own, and the Scenes they reference.
func (r *XRSessionReconciler) SetupWithManager(mgr ctrl.Manager) error {
	if err := mgr.GetFieldIndexer().IndexField(context.Background(), &v1.XRSession{}, sceneRefIndex,
		func(o client.Object) []string { return []string{o.(*v1.XRSession).Spec.SceneRef} }); err != nil {
		return err
	}
	sessionsOf := func(ctx context.Context, o client.Object) []reconcile.Request {
		var list v1.XRSessionList
		if err := r.List(ctx, &list, client.InNamespace(o.GetNamespace()),
			client.MatchingFields{sceneRefIndex: o.GetName()}); err != nil {
			return nil
		}
		out := make([]reconcile.Request, 0, len(list.Items))
		for _, x := range list.Items {
			out = append(out, reconcile.Request{NamespacedName: types.NamespacedName{Namespace: x.Namespace, Name: x.Name}})
		}
		return out
	}
	return ctrl.NewControllerManagedBy(mgr).
		For(&v1.XRSession{}).
		Owns(&appsv1.Deployment{}).
		Owns(&corev1.Service{}).
		Owns(&corev1.Secret{}).
		Owns(&networkingv1.Ingress{}).
		Owns(&networkingv1.NetworkPolicy{}).
		Watches(&corev1.Pod{}, handler.EnqueueRequestsFromMapFunc(byLabel(objects.LabelSession))).
		Watches(&v1.Scene{}, handler.EnqueueRequestsFromMapFunc(sessionsOf)).
		Named("xrsession").
		WithOptions(controllerOptions()).
		Complete(r)
}
