# `kubectl apply -k deploy/k8s`: dpnet with a CPU learner (the base, ./base; read its kustomization.yaml
# first: the keys and the curriculum come from files you make there).
# A GPU learner instead: `kubectl apply -k deploy/k8s/overlays/gpu`.
# Your own settings (namespace, registry, storage class, actor count) belong in an overlay of your own
# with `resources: [<path to>/deploy/k8s/base]`.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - base
