# Stateless replicas of spheremapd over one PostgreSQL database (docs/FLEET.md). Clients balance
# over them themselves (the headless Service resolves to every ready replica: service.yaml) and
# skip one that fails its health check; a replica's death is retried on another.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: spheremapd
  labels:
    app.kubernetes.io/name: spheremapd
spec:
  replicas: 3
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: spheremapd
  template:
    metadata:
      labels:
        app.kubernetes.io/name: spheremapd
    spec:
      # SIGTERM drains (streams finish their sphere, RPCs complete) within drain-seconds (20).
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        fsGroup: 999
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: spheremapd
      containers:
        - name: spheremapd
          image: spheremapd:latest  # deploy/Dockerfile
          args: ["--config", "/etc/spheremap/spheremapd.toml"]
          env:
            # libpq reads it (never the command line or the config).
            - name: PGPASSWORD
              valueFrom:
                secretKeyRef:
                  name: spheremap-db
                  key: password
          ports:
            - name: grpc
              containerPort: 50051
          # gRPC health checking (grpc.health.v1), which spheremapd serves for "" and
          # "spheremap.v1.MapService"; unready while it drains.
          readinessProbe:
            grpc:
              port: 50051
              service: spheremap.v1.MapService
            periodSeconds: 2
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: config
              mountPath: /etc/spheremap/spheremapd.toml
              subPath: spheremapd.toml
              readOnly: true
            - name: db
              mountPath: /etc/spheremap/db
              readOnly: true
            - name: tls
              mountPath: /etc/spheremap/tls
              readOnly: true
            - name: tokens
              mountPath: /etc/spheremap/tokens
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: spheremapd-config
        - name: db
          secret:
            secretName: spheremap-db
            items:
              - key: ca.pem
                path: ca.pem
        - name: tls
          secret:
            secretName: spheremapd-tls
        - name: tokens
          secret:
            secretName: spheremapd-tokens
