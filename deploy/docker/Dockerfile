# syntax=docker/dockerfile:1
# The images of compose.yaml, from one file.
#
#   online (a machine with a registry): `docker compose up --build` builds the target
#   `app`: the workspace compiled in a Rust builder stage, copied into a Debian bookworm
#   slim runtime. BuildKit (the default builder of Docker >= 23 and compose v2) builds
#   only the stages `app` needs.
#
#   offline (no registry, as on the CI machine): deploy/docker/build-offline.sh builds the
#   targets `prebuilt`, `prometheus` and `alertmanager` FROM a Debian root made by debootstrap and
#   `docker import`ed as RUNTIME_BASE, with the binaries built on the host in the build
#   context's bin/. Those stages come before the builder on purpose: the legacy builder
#   (docker-compose v1, Docker 20.10) builds every stage up to its target.
#
# Every image: the binaries in /usr/local/bin, the deploy/ files (service, zenoh and
# compose configs, scenes, the default model) in /opt/layerguard/deploy, working directory
# /opt/layerguard (the configs' relative paths start there), user `layerguard`.

ARG RUNTIME_BASE=debian:bookworm-slim
ARG RUST_IMAGE=rust:1.95-bookworm

FROM ${RUNTIME_BASE} AS runtime
# The offline base has these already (debootstrap --include); the online one installs them.
# curl answers the health checks; ca-certificates for TLS endpoints; libaravis-0.8 is the
# profiler's GigE Vision stack.
RUN if ! command -v curl >/dev/null || ! ldconfig -p | grep -q libaravis-0.8; then \
        apt-get update \
        && apt-get install -y --no-install-recommends ca-certificates curl libaravis-0.8-0 \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
    && useradd --system --user-group --uid 10001 --home-dir /var/lib/layerguard \
        --create-home --shell /usr/sbin/nologin layerguard \
    && mkdir -p /var/lib/layerguard/archive /var/lib/layerguard/certs \
    && chown -R layerguard:layerguard /var/lib/layerguard
COPY deploy/docker/listening.sh /usr/local/bin/listening
COPY deploy/config/ /opt/layerguard/deploy/config/
COPY deploy/compose/config/ /opt/layerguard/deploy/compose/config/
COPY deploy/zenoh/ /opt/layerguard/deploy/zenoh/
COPY deploy/sim/ /opt/layerguard/deploy/sim/
COPY deploy/demo/ /opt/layerguard/deploy/demo/
COPY deploy/models/default.json /opt/layerguard/deploy/models/default.json
WORKDIR /opt/layerguard
ENV RUST_LOG=info,zenoh=warn
USER layerguard
# Every service stops cleanly on SIGTERM (what `docker stop` sends).
STOPSIGNAL SIGTERM
CMD ["layerguard", "--help"]

# Offline: the binaries the host built (bin/ of the context build-offline.sh assembles).
FROM runtime AS prebuilt
COPY bin/ /usr/local/bin/

# Offline Prometheus: Debian's package, from the same debootstrapped base (online,
# compose pulls prom/prometheus instead). /bin/prometheus as in the official image.
FROM ${RUNTIME_BASE} AS prometheus
RUN mkdir -p /prometheus && chown nobody:nogroup /prometheus
USER nobody
EXPOSE 9090
ENTRYPOINT ["/bin/prometheus"]
CMD ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus"]

# Offline Alertmanager: Debian's prometheus-alertmanager package, from the same base
# (online, compose pulls prom/alertmanager instead; the flags are the same).
FROM ${RUNTIME_BASE} AS alertmanager
RUN mkdir -p /alertmanager && chown nobody:nogroup /alertmanager
USER nobody
EXPOSE 9093
ENTRYPOINT ["/usr/bin/prometheus-alertmanager"]
CMD ["--config.file=/etc/alertmanager/alertmanager.yml", "--storage.path=/alertmanager"]

# Online: build the workspace.
FROM ${RUST_IMAGE} AS builder
RUN apt-get update \
    && apt-get install -y --no-install-recommends libaravis-dev libusb-1.0-0-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked --workspace --bins \
    && mkdir -p /out \
    && find target/release -maxdepth 1 -type f -executable -name 'layerguard*' \
        -exec cp {} /out/ \;

FROM runtime AS app
COPY --from=builder /out/ /usr/local/bin/
