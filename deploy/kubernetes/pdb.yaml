# Voluntary disruptions (node drains, upgrades) keep at least two replicas serving.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: spheremapd
  labels:
    app.kubernetes.io/name: spheremapd
spec:
  minAvailable: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: spheremapd
