# Strategic-merge patch of the base's learner: the CUDA image and one GPU.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: dpnet-learner
spec:
  template:
    spec:
      tolerations:  # GPU node pools are commonly tainted nvidia.com/gpu:NoSchedule
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: learner
          image: dpnet:cuda
          resources:
            limits:
              nvidia.com/gpu: 1
