# Patroni (Debian: patroni, etcd-server) keeping the map database highly available: one primary,
# streaming-replication standbys, automatic failover through etcd. One file per database node;
# `name` and the addresses change per node. spheremapd connects to the primary through the
# address Patroni's REST API (or HAProxy / a Kubernetes Service on role=master) publishes, and may
# read from standbys (docs/FLEET.md, "High availability of the database").
scope: spheremap-maps
namespace: /service/
name: maps-db-1

restapi:
  listen: 0.0.0.0:8008
  connect_address: 10.0.0.11:8008

etcd3:
  hosts: 10.0.0.21:2379,10.0.0.22:2379,10.0.0.23:2379

bootstrap:
  dcs:
    ttl: 30
    loop_wait: 10
    retry_timeout: 10
    # A standby more than 16 MB of WAL behind is not promoted (a lost batch is a map revision
    # gone: rather wait).
    maximum_lag_on_failover: 16777216
    # Commits wait for one standby: a failover loses no acknowledged batch.
    synchronous_mode: true
    postgresql:
      use_pg_rewind: true
      parameters:
        wal_level: replica
        hot_standby: "on"
        max_wal_senders: 10
        max_replication_slots: 10
        wal_keep_size: 1GB
        synchronous_commit: "on"
        # Maps are read by many replicas: more connections than a default install.
        max_connections: 400
        shared_buffers: 4GB
        effective_cache_size: 12GB
  initdb:
    - encoding: UTF8
    - data-checksums
  post_bootstrap: /etc/patroni/post_bootstrap.sh  # CREATE DATABASE maps; CREATE EXTENSION postgis; role spheremap

postgresql:
  listen: 0.0.0.0:5432
  connect_address: 10.0.0.11:5432
  data_dir: /var/lib/postgresql/15/maps
  bin_dir: /usr/lib/postgresql/15/bin
  authentication:
    superuser:
      username: postgres
      password: REPLACE-ME
    replication:
      username: replicator
      password: REPLACE-ME
  pg_hba:
    - hostssl replication replicator 10.0.0.0/24 scram-sha-256
    - hostssl maps spheremap 10.0.0.0/16 scram-sha-256
    - local all postgres peer

tags:
  nofailover: false
  noloadbalance: false
  clonefrom: false
