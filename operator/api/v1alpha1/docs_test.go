package v1alpha1

import (
	"os"
	"path/filepath"
	"sort"
	"testing"

	apiextensionsv1 "k8s.io/apiextensions-apiserver/pkg/apis/apiextensions/v1"
	"sigs.k8s.io/yaml"
)

// crdFiles are the CRDs as controller-gen writes them into the chart.
func crdFiles(t *testing.T) []string {
	files, _ := filepath.Glob(filepath.Join("..", "..", "..", "charts", "instantxr", "files", "crds", "instantxr.dev_*.yaml"))
	if len(files) != 2 {
		t.Fatalf("want the 2 CRDs of the chart, found %v", files)
	}
	return files
}

// undocumented lists the fields under path with no description (what `kubectl explain` would show blank).
func undocumented(path string, s apiextensionsv1.JSONSchemaProps) []string {
	var out []string
	if s.Description == "" {
		out = append(out, path)
	}
	for name, p := range s.Properties {
		out = append(out, undocumented(path+"."+name, p)...)
	}
	if s.Items != nil && s.Items.Schema != nil {
		for _, f := range undocumented(path+"[]", *s.Items.Schema) {
			if f != path+"[]" { // a list's items are described by the list
				out = append(out, f)
			}
		}
	}
	return out
}

func TestEveryFieldOfBothCRDsIsDescribed(t *testing.T) {
	for _, f := range crdFiles(t) {
		b, err := os.ReadFile(f)
		if err != nil {
			t.Fatal(err)
		}
		var crd apiextensionsv1.CustomResourceDefinition
		if err := yaml.Unmarshal(b, &crd); err != nil {
			t.Fatal(err)
		}
		for _, v := range crd.Spec.Versions {
			root := *v.Schema.OpenAPIV3Schema
			var blank []string
			for _, top := range []string{"spec", "status"} {
				blank = append(blank, undocumented(crd.Spec.Names.Singular+"."+top, root.Properties[top])...)
			}
			sort.Strings(blank)
			if len(blank) > 0 {
				t.Errorf("%s: %d fields have no description (kubectl explain shows them blank): %v",
					filepath.Base(f), len(blank), blank)
			}
		}
	}
}
