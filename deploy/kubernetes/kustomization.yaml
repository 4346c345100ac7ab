# kubectl apply -k deploy/kubernetes   (after creating the Secrets: secrets.example.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - deployment.yaml
  - service.yaml
  - pdb.yaml
