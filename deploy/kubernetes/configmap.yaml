# spheremapd's configuration for the replicas (the same TOML as deploy/spheremapd.toml): every
# replica serves every map of one PostgreSQL database. The password is not here: PGPASSWORD
# comes from the Secret spheremap-db (deployment.yaml).
apiVersion: v1
kind: ConfigMap
metadata:
  name: spheremapd-config
  labels:
    app.kubernetes.io/name: spheremapd
data:
  spheremapd.toml: |
    store = "postgresql://spheremap@spheremap-db-primary:5432/maps?sslmode=verify-full&sslrootcert=/etc/spheremap/db/ca.pem"
    listen = "0.0.0.0:50051"
    tokens = "/etc/spheremap/tokens/tokens"
    tls-cert = "/etc/spheremap/tls/tls.crt"
    tls-key = "/etc/spheremap/tls/tls.key"
    threads = 4
    max-queued = 4096
    max-k = 64
    max-ingest-mib = 512
    max-message-mib = 4
    drain-seconds = 20
    log-json = true
