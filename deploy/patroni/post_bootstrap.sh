#!/bin/sh
# Run once by Patroni on the new primary (bootstrap.post_bootstrap): the maps database, PostGIS
# in it, and the role spheremapd connects as (its password set separately: ALTER ROLE ... PASSWORD).
set -eu
psql -v ON_ERROR_STOP=1 -d postgres -c "CREATE ROLE spheremap LOGIN"
psql -v ON_ERROR_STOP=1 -d postgres -c "CREATE DATABASE maps OWNER spheremap"
psql -v ON_ERROR_STOP=1 -d maps -c "CREATE EXTENSION postgis"
