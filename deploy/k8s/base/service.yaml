# The learner's address for the actors: tcp://dpnet-learner:5555. dpnet derives four endpoints from it
# (protocol/endpoints.py): control 5555 (ROUTER), trajectories 5556 (PULL), parameters 5557 (PUB),
# metrics 5558 (PUB). Every port is CURVE-encrypted and authenticated by the learner.
apiVersion: v1
kind: Service
metadata:
  name: dpnet-learner
  labels:
    app.kubernetes.io/name: dpnet
    app.kubernetes.io/component: learner
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: dpnet
    app.kubernetes.io/component: learner
  ports:
    - name: control
      port: 5555
      targetPort: control
      protocol: TCP
    - name: trajectories
      port: 5556
      targetPort: trajectories
      protocol: TCP
    - name: parameters
      port: 5557
      targetPort: parameters
      protocol: TCP
    - name: metrics
      port: 5558
      targetPort: metrics
      protocol: TCP
