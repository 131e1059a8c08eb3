# The actors: each pod is one `dpnet actor` process stepping the run's environments (actors.envs_per_actor
# of the curriculum) and streaming unrolls to the learner. Scale with
#   kubectl scale deployment/dpnet-actor --replicas=8
# An actor gets its task, model and environment settings from the learner, reconnects with back-off
# while the learner is away, and a replaced pod joins as a new incarnation.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: dpnet-actor
  labels:
    app.kubernetes.io/name: dpnet
    app.kubernetes.io/component: actor
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: dpnet
      app.kubernetes.io/component: actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: dpnet
        app.kubernetes.io/component: actor
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      terminationGracePeriodSeconds: 30
      containers:
        - name: actor
          image: dpnet:latest
          imagePullPolicy: IfNotPresent
          command: ["dpnet", "actor", "--connect", "tcp://dpnet-learner:5555", "--keys", "/etc/dpnet/keys",
                    "--name", "$(POD_NAME)", "--threads", "1"]
          env:
            - name: POD_NAME  # the actor's name in `dpnet status` and the learner's accounting
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: OMP_NUM_THREADS
              value: "1"
            - name: MKL_NUM_THREADS
              value: "1"
            - name: OPENBLAS_NUM_THREADS
              value: "1"
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              memory: 6Gi
          volumeMounts:
            - name: actor-keys
              mountPath: /etc/dpnet/keys
              readOnly: true
            - name: tmp  # NLE makes a temporary directory per environment
              mountPath: /tmp
      volumes:
        - name: actor-keys
          secret:
            secretName: dpnet-actor-keys
            defaultMode: 0440
        - name: tmp
          emptyDir: {}
