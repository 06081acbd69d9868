package controller

import (
	"context"
	"strings"
	"testing"

	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/apis/meta/v1/unstructured"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/yaml"
)

// The API server itself rejects bad Scenes and XRSessions (OpenAPI and CEL rules in the CRDs), with a message
// that says what is wrong; unknown fields are refused, as kubectl's strict field validation asks.
func TestAdmissionRejectsBadSpecsWithReadableMessages(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	cases := []struct{ name, manifest, want string }{
		{"not a url", `kind: Scene
spec: {photos: {url: "ftp://x/y.tar", sha256: ` + testSHA + `}}`, "spec.photos.url"},
		{"url without sha256", `kind: Scene
spec: {photos: {url: "https://x/y.tar"}}`, "an archive url needs its sha256"},
		{"both url and pvc", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `, pvc: {claimName: c}}}`, "give exactly one of url or pvc"},
		{"no photos", `kind: Scene
spec: {photos: {}}`, "give exactly one of url or pvc"},
		{"short sha256", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: abc}}`, "spec.photos.sha256"},
		{"negative steps", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, training: {steps: -5}}`, "spec.training.steps"},
		{"negative duration", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, training: {duration: "-10m"}}`, "duration must be positive"},
		{"unknown sampler", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, training: {steps: 10, sampler: fast}}`, `spec.training.sampler: Unsupported value: "fast"`},
		{"empty budget", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, training: {}}`, "give at least one of steps, duration or targetPSNR"},
		{"path escaping the volume", `kind: Scene
spec: {photos: {pvc: {claimName: c, path: "a/../../etc"}}}`, "path must stay inside the volume"},
		{"asset name", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, assets: [{name: "Big Cube", source: x.glb}]}`, "spec.assets[0].name"},
		{"two scales", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, alignment: {cameraHeight: 1.6, metresPerUnit: 0.3}}`,
			"give cameraHeight or metresPerUnit, not both"},
		{"far translation", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, alignment: {translation: [0, 1e9, 0]}}`,
			"spec.alignment.translation[1]"},
		{"unknown field", `kind: Scene
spec: {photos: {url: "https://x/y.tar", sha256: ` + testSHA + `}, trainnig: {steps: 5}}`, `unknown field "spec.trainnig"`},
		{"too many renderers", `kind: XRSession
spec: {sceneRef: room, renderers: 1000}`, "spec.renderers"},
		{"negative renderers", `kind: XRSession
spec: {sceneRef: room, renderers: -1}`, "spec.renderers"},
		{"unknown mode", `kind: XRSession
spec: {sceneRef: room, mode: stripes}`, "spec.mode"},
		{"no scene", `kind: XRSession
spec: {renderers: 2}`, "spec.sceneRef"},
	}
	for i, c := range cases {
		t.Run(c.name, func(t *testing.T) {
			u := &unstructured.Unstructured{}
			if err := yaml.Unmarshal([]byte("apiVersion: instantxr.dev/v1alpha1\n"+c.manifest), &u.Object); err != nil {
				t.Fatal(err)
			}
			u.SetNamespace(ns)
			u.SetName("bad-" + string(rune('a'+i)))
			err := k8s.Create(context.Background(), u, client.FieldValidation(metav1.FieldValidationStrict))
			if err == nil {
				t.Fatalf("accepted:\n%s", c.manifest)
			}
			if !strings.Contains(err.Error(), c.want) {
				t.Errorf("the error should mention %q:\n%v", c.want, err)
			}
		})
	}
	// and a good one passes, its defaults filled in
	u := &unstructured.Unstructured{}
	must(t, yaml.Unmarshal([]byte(`apiVersion: instantxr.dev/v1alpha1
kind: XRSession
metadata: {name: good}
spec: {sceneRef: room}`), &u.Object))
	u.SetNamespace(ns)
	must(t, k8s.Create(context.Background(), u, client.FieldValidation(metav1.FieldValidationStrict)))
	spec := u.Object["spec"].(map[string]any)
	if spec["renderers"] != int64(1) || spec["fps"] != int64(30) || spec["mode"] != "frames" || spec["idleTimeout"] != "5m" {
		t.Errorf("defaults %v", spec)
	}
}
