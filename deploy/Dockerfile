# Container recipe for spheremapd, built from Debian 12 packages only (no other downloads).
#   docker build -f deploy/Dockerfile -t spheremapd .
#   docker run -p 50051:50051 -v /srv/maps:/var/lib/spheremap/maps \
#     -v /srv/spheremap/tokens:/etc/spheremap/tokens:ro -v /srv/spheremap/tls:/etc/spheremap/tls:ro spheremapd
# The config serves TLS with a token file (docs/SECURITY.md): mount both.
# The same image runs the map inspector beside it (docs/SERVER.md, "The web inspector"):
#   docker run -p 8080:8080 -v /srv/spheremap/tls:/etc/spheremap/tls:ro spheremapd \
#     spheremap-web --server spheremapd.internal:50051 --ca /etc/spheremap/tls/ca.pem \
#       --listen 0.0.0.0:8080 --tls-cert /etc/spheremap/tls/web.pem --tls-key /etc/spheremap/tls/web.key
FROM debian:12 AS build
COPY . /src
WORKDIR /src
# npm ci: the inspector page's packages from the npm registry, as package-lock.json pins them.
RUN bash scripts/install-deps.sh && \
    (cd web/app && npm ci --no-audit --no-fund) && \
    cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSPHEREMAP_BUILD_TESTS=OFF -DSPHEREMAP_BUILD_BENCHMARKS=OFF && \
    cmake --build /build --target spheremapd spheremap spheremap-places spheremap-web web_app -j2

FROM debian:12
RUN apt-get update && apt-get install -y --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libsqlite3-0 libzstd1 libdraco7 libopencv-core406 libopencv-imgproc406 \
      libopencv-imgcodecs406 libopencv-calib3d406 libopencv-features2d406 libopencv-video406 libspdlog1.10 libfmt9 \
      libabsl20220623 libgomp1 libopenexr-3-1-30 libpng16-16 libdeflate0 libceres3 libtorch1.13 libjpeg62-turbo \
      libwebp7 libssl3 libpq5 libproj25 libcpp-httplib0.11 && \
    rm -rf /var/lib/apt/lists/* && \
    useradd --system --home /var/lib/spheremap spheremap && install -d -o spheremap /var/lib/spheremap/maps
# spheremapd ranks places with libtorch; spheremap (inspect, ingest, ...) hands localize and
# relocalise to spheremap-places beside it.
COPY --from=build /build/bin/spheremapd /build/bin/spheremap /build/bin/spheremap-places /build/bin/spheremap-web /usr/local/bin/
COPY --from=build /build/share/spheremap/web /usr/share/spheremap/web
COPY deploy/spheremapd.toml /etc/spheremap/spheremapd.toml
USER spheremap
EXPOSE 50051
STOPSIGNAL SIGTERM
# The config listens on all interfaces with TLS and the mounted token file.
CMD ["spheremapd", "--config", "/etc/spheremap/spheremapd.toml"]
