// Package controller holds the reconcilers: they compare what a Scene or XRSession asks for with what
// exists, make one step of progress, and write what they saw into status. What the objects look like is
// internal/objects' business.
package controller

import (
	"context"

	"k8s.io/apimachinery/pkg/api/equality"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/runtime"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/client/apiutil"
	"sigs.k8s.io/controller-runtime/pkg/controller"
	"sigs.k8s.io/controller-runtime/pkg/controller/controllerutil"
)

// FieldOwner is the operator's name in server-side apply.
const FieldOwner = client.FieldOwner("instantxr-operator")

// apply makes obj exist as built (server-side apply, owned by `owner`): fields it leaves out keep the API
// server's defaults, so applying the same object again changes nothing and wakes nobody.
func apply(ctx context.Context, c client.Client, scheme *runtime.Scheme, owner, obj client.Object) error {
	gvk, err := apiutil.GVKForObject(obj, scheme)
	if err != nil {
		return err
	}
	obj.GetObjectKind().SetGroupVersionKind(gvk)
	if err := controllerutil.SetControllerReference(owner, obj, scheme); err != nil {
		return err
	}
	return c.Patch(ctx, obj, client.Apply, FieldOwner, client.ForceOwnership) //nolint:staticcheck // typed objects
}

// setCondition sets a condition, with the observed generation; it reports whether anything changed.
func setCondition(conds *[]metav1.Condition, gen int64, typ string, ok bool, reason, msg string) bool {
	status := metav1.ConditionFalse
	if ok {
		status = metav1.ConditionTrue
	}
	return meta.SetStatusCondition(conds, metav1.Condition{Type: typ, Status: status, Reason: reason, Message: msg,
		ObservedGeneration: gen})
}

// controllerOptions: a couple of objects at once; failures are retried by the default per-item exponential
// backoff (5 ms doubling to 1000 s).
func controllerOptions() controller.Options {
	return controller.Options{MaxConcurrentReconciles: 2}
}

// writeStatus writes obj's status if it differs from before (a conflict: look again), then hands back the
// reconcile's own result.
func writeStatus(ctx context.Context, c client.Client, obj client.Object, before, after any, res ctrl.Result,
	err error) (ctrl.Result, error) {
	if !equality.Semantic.DeepEqual(before, after) {
		if uerr := c.Status().Update(ctx, obj); uerr != nil {
			if apierrors.IsConflict(uerr) {
				return ctrl.Result{Requeue: true}, nil
			}
			return ctrl.Result{}, uerr
		}
	}
	return res, err // an error is retried by controller-runtime with exponential backoff
}
