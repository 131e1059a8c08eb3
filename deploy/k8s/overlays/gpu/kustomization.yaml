# The learner on a GPU node: `kubectl apply -k deploy/k8s/overlays/gpu`. It asks for one nvidia.com/gpu
# (the NVIDIA device plugin must run on the cluster) and runs the CUDA image, dpnet:cuda, built with
#   docker build --build-arg BASE=nvidia/cuda:13.0.1-runtime-ubuntu24.04 --build-arg TORCH_INDEX=https://pypi.org/simple -t dpnet:cuda .
# The learner's device stays the curriculum's learner.device (auto picks cuda). Actors keep the CPU image.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - ../../base

patches:
  - path: learner-gpu.yaml
