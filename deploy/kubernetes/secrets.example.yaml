# The Secrets the replicas mount (examples: replace every value, or create them with
#   kubectl create secret generic spheremap-db --from-literal=password=... --from-file=ca.pem
#   kubectl create secret tls spheremapd-tls --cert=server.pem --key=server.key
#   kubectl create secret generic spheremapd-tokens --from-file=tokens   # spheremap token create ...
# ). The database password reaches libpq as PGPASSWORD (deployment.yaml), the CA as a file.
apiVersion: v1
kind: Secret
metadata:
  name: spheremap-db
  labels:
    app.kubernetes.io/name: spheremapd
type: Opaque
stringData:
  password: "REPLACE-ME"
  ca.pem: "-----BEGIN CERTIFICATE-----\nREPLACE-ME\n-----END CERTIFICATE-----\n"
---
apiVersion: v1
kind: Secret
metadata:
  name: spheremapd-tls
  labels:
    app.kubernetes.io/name: spheremapd
type: kubernetes.io/tls
stringData:
  tls.crt: "-----BEGIN CERTIFICATE-----\nREPLACE-ME\n-----END CERTIFICATE-----\n"
  tls.key: "-----BEGIN PRIVATE KEY-----\nREPLACE-ME\n-----END PRIVATE KEY-----\n"
---
apiVersion: v1
kind: Secret
metadata:
  name: spheremapd-tokens
  labels:
    app.kubernetes.io/name: spheremapd
type: Opaque
stringData:
  tokens: "# spheremap token create --scope read,localize --maps '*' >> tokens\n"
