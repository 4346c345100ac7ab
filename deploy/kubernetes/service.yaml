# Headless: the DNS name resolves to every ready replica's address, so that gRPC clients balance
# over them themselves (round robin, health checked: `--server dns:///spheremapd.NAMESPACE:50051`)
# instead of holding one long-lived connection through a virtual IP.
apiVersion: v1
kind: Service
metadata:
  name: spheremapd
  labels:
    app.kubernetes.io/name: spheremapd
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: spheremapd
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
