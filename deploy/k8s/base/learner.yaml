# The learner: one replica, its run directories on a PersistentVolume (runs/ of `dpnet run`).
#
# It starts the ConfigMap's curriculum as the run directory /var/lib/dpnet/runs/$DPNET_RUN_NAME. A
# restarted pod (node drain, crash, `kubectl rollout restart`) continues that run from its latest
# checkpoint (`--resume`); once the run has finished it serves idle, and `dpnet submit` queues more
# curricula (their run directories are made under the same volume). SIGTERM checkpoints, then exits.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: dpnet-learner
  labels:
    app.kubernetes.io/name: dpnet
    app.kubernetes.io/component: learner
spec:
  serviceName: dpnet-learner
  replicas: 1  # one learner per curriculum; actors of every run connect to it
  selector:
    matchLabels:
      app.kubernetes.io/name: dpnet
      app.kubernetes.io/component: learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: dpnet
        app.kubernetes.io/component: learner
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001   # the image's dpnet user
        runAsGroup: 10001
        fsGroup: 10001     # makes the volume writable and the key files readable for it
      terminationGracePeriodSeconds: 120  # SIGTERM: the learner writes a checkpoint before it exits
      containers:
        - name: learner
          image: dpnet:latest
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          args:
            - |
              set -eu
              run="/var/lib/dpnet/runs/${DPNET_RUN_NAME}"
              set -- dpnet learner --bind tcp://0.0.0.0:5555 --keys /etc/dpnet/keys --runs-root /var/lib/dpnet/runs --threads "${DPNET_THREADS}"
              state="$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1])).get("state", ""))' "$run/summary.json" 2>/dev/null || true)"
              if [ "$state" = finished ] || [ "$state" = cancelled ]; then
                echo "dpnet: $run is $state; serving idle (dpnet submit queues another curriculum)" >&2
                exec "$@"
              elif [ -e "$run/checkpoints/latest.pt" ] || [ -e "$run/checkpoints/previous.pt" ]; then
                echo "dpnet: continuing $run from its checkpoint" >&2
                exec "$@" --config "$run/config.yaml" --run-dir "$run" --resume
              else
                exec "$@" --config /etc/dpnet/curriculum/curriculum.yaml --run-dir "$run"
              fi
          env:
            - name: DPNET_RUN_NAME  # the run directory's name on the volume; a new name starts a new run
              value: curriculum
            - name: DPNET_THREADS   # torch threads of the learner (match the CPU request)
              value: "2"
          ports:
            - name: control
              containerPort: 5555
            - name: trajectories
              containerPort: 5556
            - name: parameters
              containerPort: 5557
            - name: metrics
              containerPort: 5558
          # `dpnet status` exits 0 when the learner answered within --timeout, 1 otherwise
          startupProbe:
            exec:
              command: ["dpnet", "status", "--learner", "tcp://127.0.0.1:5555", "--keys", "/etc/dpnet/admin", "--timeout", "5"]
            periodSeconds: 10
            timeoutSeconds: 10
            failureThreshold: 30  # five minutes to import torch and bind
          readinessProbe:
            exec:
              command: ["dpnet", "status", "--learner", "tcp://127.0.0.1:5555", "--keys", "/etc/dpnet/admin", "--timeout", "5"]
            periodSeconds: 15
            timeoutSeconds: 10
            failureThreshold: 2
          livenessProbe:
            exec:
              command: ["dpnet", "status", "--learner", "tcp://127.0.0.1:5555", "--keys", "/etc/dpnet/admin", "--timeout", "5"]
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 5   # 2.5 minutes without an answer: restart (the run resumes from its checkpoint)
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              memory: 16Gi
          volumeMounts:
            - name: runs
              mountPath: /var/lib/dpnet/runs
            - name: learner-keys
              mountPath: /etc/dpnet/keys
              readOnly: true
            - name: admin-keys
              mountPath: /etc/dpnet/admin
              readOnly: true
            - name: curriculum
              mountPath: /etc/dpnet/curriculum
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: learner-keys
          secret:
            secretName: dpnet-learner-keys
            defaultMode: 0440  # owner root, group fsGroup: only this pod's user reads them
        - name: admin-keys
          secret:
            secretName: dpnet-admin-keys
            defaultMode: 0440
        - name: curriculum
          configMap:
            name: dpnet-curriculum
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata:
        name: runs
      spec:
        accessModes: ["ReadWriteOnce"]
        # storageClassName: fast-ssd   # your cluster's default class if unset
        resources:
          requests:
            storage: 20Gi
