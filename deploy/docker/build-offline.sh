#!/usr/bin/env bash
# Builds the images of compose.yaml with no image registry:
#   1. a Debian bookworm root by debootstrap (Debian's mirror is the only thing fetched),
#      `docker import`ed as layerguard-base:bookworm;
#   2. layerguard:offline, target `prebuilt` of deploy/docker/Dockerfile FROM that base,
#      with the binaries the host built (target/debug by default: this host is Debian 12
#      too, so their glibc matches the base's);
#   3. layerguard-prometheus:offline, target `prometheus`: Debian's prometheus package;
#   4. layerguard-alertmanager:offline, target `alertmanager`: Debian's
#      prometheus-alertmanager package.
# Idempotent: each image carries a label with the hash of what went into it and is
# rebuilt only when that changed. Needs root (debootstrap), docker and debootstrap.
#
#   deploy/docker/build-offline.sh              # binaries from target/debug
#   LAYERGUARD_BIN_DIR=target/release deploy/docker/build-offline.sh
#   deploy/docker/build-offline.sh --base-only  # step 1 only: no binaries needed (CI
#                                               # makes the base while it compiles)
#
# Then: docker-compose -f compose.yaml -f deploy/compose/offline.yaml up -d
set -euo pipefail

base_only=false
case ${1:-} in
    --base-only) base_only=true ;;
    "") ;;
    *) printf 'usage: %s [--base-only]\n' "$0" >&2; exit 2 ;;
esac

root=$(cd "$(dirname "$0")/../.." && pwd)
bin_dir=${LAYERGUARD_BIN_DIR:-$root/target/debug}
work=${LAYERGUARD_OFFLINE_DIR:-$root/target/offline}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
suite=bookworm
# What the images need at run time beyond minbase: curl for the health checks, libaravis
# (the profiler's GigE Vision driver), wget for
# Prometheus's and Alertmanager's (their official images have only busybox wget),
# prometheus and prometheus-alertmanager for their images.
packages=ca-certificates,curl,wget,libaravis-0.8-0,prometheus,prometheus-alertmanager
base=layerguard-base:bookworm
app=${LAYERGUARD_IMAGE:-layerguard:offline}
prom=${LAYERGUARD_PROMETHEUS_IMAGE:-layerguard-prometheus:offline}
alertmanager=${LAYERGUARD_ALERTMANAGER_IMAGE:-layerguard-alertmanager:offline}
binaries=(layerguard layerguard-robot-io layerguard-profiler layerguard-pose-fusion
    layerguard-cleaning layerguard-inspector layerguard-alerting layerguard-viewer
    layerguard-robot-emulator layerguard-profiler-emulator)

say() { printf 'build-offline: %s\n' "$*" >&2; }
die() { say "$*"; exit 1; }

command -v docker >/dev/null || die "docker is not installed (apt-get install docker.io)."
docker info >/dev/null 2>&1 || die "the Docker engine does not answer (is dockerd running, are you root?)."
if ! $base_only; then
    for b in "${binaries[@]}"; do
        [[ -x $bin_dir/$b ]] || die "$bin_dir/$b is missing: run cargo build --workspace first."
    done
fi

label() { docker image inspect --format "{{ index .Config.Labels \"layerguard.stamp\" }}" "$1" 2>/dev/null || true; }
image_id() { docker image inspect --format '{{ .Id }}' "$1" 2>/dev/null || true; }
# The image a rebuild replaced keeps its layers until removed (refused while in use: fine).
drop_old() { [[ -n $1 && $1 != "$(image_id "$2")" ]] && docker image rm "$1" >/dev/null 2>&1 || true; }

# 1. The base.
base_stamp=$(printf '%s\n' "$suite" "$packages" | sha256sum | cut -c1-16)
if [[ $(label "$base") == "$base_stamp" ]]; then
    say "$base is current."
else
    command -v debootstrap >/dev/null || die "debootstrap is not installed (apt-get install debootstrap)."
    [[ $(id -u) == 0 ]] || die "debootstrap needs root."
    rootfs=$work/rootfs
    rm -rf "$rootfs"
    mkdir -p "$work"
    say "debootstrap $suite (minbase + $packages) into $rootfs ..."
    debootstrap --variant=minbase --include="$packages" "$suite" "$rootfs" "$mirror" \
        >"$work/debootstrap.log" 2>&1 || die "debootstrap failed; see $work/debootstrap.log."
    # Nothing of apt's caches or the host's resolver is worth shipping.
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
        "$rootfs"/tmp/* "$rootfs"/etc/resolv.conf "$rootfs"/etc/hostname
    say "docker import as $base ..."
    old=$(image_id "$base")
    tar --numeric-owner -C "$rootfs" -c . | docker import \
        --change "LABEL layerguard.stamp=$base_stamp" \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'CMD ["/bin/bash"]' - "$base" >/dev/null
    drop_old "$old" "$base"
    rm -rf "$rootfs"
fi

if $base_only; then
    say "base ready: $base"
    exit 0
fi

# 2. to 4. The images, from a context of the binaries and the deploy files.
context=$work/context
rm -rf "$context"
mkdir -p "$context/bin" "$context/deploy/docker"
for b in "${binaries[@]}"; do
    # Debug info is most of a debug binary's size and of no use in a container.
    objcopy --strip-debug "$bin_dir/$b" "$context/bin/$b"
done
cp "$root/deploy/docker/listening.sh" "$context/deploy/docker/"
for d in config zenoh sim demo; do cp -r "$root/deploy/$d" "$context/deploy/"; done
mkdir -p "$context/deploy/compose" "$context/deploy/models"
cp -r "$root/deploy/compose/config" "$context/deploy/compose/"
cp "$root/deploy/models/default.json" "$context/deploy/models/"
stamp=$( (cd "$context" && find . -type f -print0 | sort -z | xargs -0 sha256sum;
    sha256sum "$root/deploy/docker/Dockerfile" | cut -d' ' -f1; echo "$base_stamp") |
    sha256sum | cut -c1-16)

build() { # image target
    if [[ $(label "$1") == "$stamp" ]]; then
        say "$1 is current."
        return
    fi
    say "docker build --target $2 -t $1 ..."
    local old
    old=$(image_id "$1")
    docker build --quiet -f "$root/deploy/docker/Dockerfile" --target "$2" \
        --build-arg RUNTIME_BASE="$base" --label layerguard.stamp="$stamp" \
        -t "$1" "$context" >/dev/null 2> >(grep -v -e '^DEPRECATED: The legacy builder' \
            -e 'Install the buildx component' -e 'docs.docker.com/go/buildx' -e '^$' >&2)
    drop_old "$old" "$1"
}
build "$app" prebuilt
build "$prom" prometheus
build "$alertmanager" alertmanager
rm -rf "$context"
say "images ready: $app $prom $alertmanager"
