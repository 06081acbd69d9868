package controller

import (
	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/labels"
	"k8s.io/apimachinery/pkg/selection"
	"sigs.k8s.io/controller-runtime/pkg/cache"
	"sigs.k8s.io/controller-runtime/pkg/client"

	"instantxr.dev/operator/internal/objects"
)

// CacheOptions limits what the operator's informers hold: of Secrets, only the session and pool token Secrets it made,
// and of pods only those of its own workloads (by label). Without this, watching Secrets and pods cached
// every one of the cluster in the operator's memory.
func CacheOptions() cache.Options {
	mine, _ := labels.NewRequirement(objects.LabelManagedBy, selection.Equals, []string{objects.ManagedBy})
	kind, _ := labels.NewRequirement(objects.LabelComponent, selection.In,
		[]string{objects.ComponentSessionToken, objects.ComponentPoolToken})
	tokens := labels.NewSelector().Add(*mine, *kind)
	workloads := labels.SelectorFromSet(labels.Set{objects.LabelManagedBy: objects.ManagedBy})
	return cache.Options{ByObject: map[client.Object]cache.ByObject{&corev1.Secret{}: {Label: tokens},
		&corev1.Pod{}: {Label: workloads}}}
}
