# dpnet on Kubernetes: one learner (StatefulSet, its run directories on a PersistentVolume), N actors
# (Deployment: `kubectl scale deployment/dpnet-actor --replicas=N`), CURVE keys as Secrets, the
# curriculum as a ConfigMap. Before `kubectl apply -k deploy/k8s` (this base via ../kustomization.yaml):
#
#   dpnet keys generate deploy/k8s/base/keys    # the key pairs the Secrets below are made from (git-ignored)
#   $EDITOR deploy/k8s/base/curriculum.yaml    # the curriculum the learner runs (a copy of curricula/minihack-room-quick.yaml)
#
# GPU learner: `kubectl apply -k deploy/k8s/overlays/gpu`. See README.md, "On Kubernetes".
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - service.yaml
  - learner.yaml
  - actors.yaml

configMapGenerator:
  # mounted at /etc/dpnet/curriculum in the learner; a new curriculum gets a new name (hash suffix),
  # which rolls the learner out. It runs as the run directory runs/$DPNET_RUN_NAME (learner.yaml).
  - name: dpnet-curriculum
    files:
      - curriculum.yaml

secretGenerator:
  # what `dpnet learner --keys` reads: its own key pair and the public keys of the roles it admits
  - name: dpnet-learner-keys
    files:
      - keys/learner.key_secret
      - keys/actor.key
      - keys/admin.key
  # what `dpnet actor --keys` reads: the learner's public key and the actors' key pair (never learner.key_secret)
  - name: dpnet-actor-keys
    files:
      - keys/learner.key
      - keys/actor.key
      - keys/actor.key_secret
  # what `dpnet status|submit|cancel|watch --keys` reads; the learner's probes ask `dpnet status` with it
  - name: dpnet-admin-keys
    files:
      - keys/learner.key
      - keys/admin.key
      - keys/admin.key_secret
