#!/bin/sh
# Build the floodswarm image where no image registry can be reached (docker/README.md):
#   1. a Debian base image from Debian's own packages (debootstrap), with the apt mirror
#      taken from this machine's apt sources;
#   2. a wheelhouse of the project and its dependencies (pip wheel, on the host);
#   3. the image, FROM that base, installed from the wheelhouse (no network in the build).
# Environment: FLOODSWARM_BASE (base image name), FLOODSWARM_IMAGE (result), PYTHON (the
# host's python for pip wheel). Where a registry is reachable, `docker compose build` alone
# does the job from the public python image.
set -eu
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BASE=${FLOODSWARM_BASE:-floodswarm-base:bookworm}
IMAGE=${FLOODSWARM_IMAGE:-floodswarm:latest}
PYTHON=${PYTHON:-python3}

if docker image inspect "$BASE" >/dev/null 2>&1; then
    echo "base image $BASE: present"
else
    command -v debootstrap >/dev/null || { echo "build-local: debootstrap is not installed (apt-get install debootstrap)" >&2; exit 2; }
    SUITE=$(. /etc/os-release && echo "$VERSION_CODENAME")
    MIRROR=$("$PYTHON" "$ROOT/docker/apt_mirror.py" "$SUITE")
    DIR=$(mktemp -d)
    trap 'rm -rf "$DIR"' EXIT
    echo "base image $BASE: debootstrap $SUITE from $MIRROR"
    debootstrap --variant=minbase --include=python3,python3-venv "$SUITE" "$DIR" "$MIRROR" >"$DIR.log" 2>&1 \
        || { tail -n 20 "$DIR.log" >&2; echo "build-local: debootstrap failed (log above)" >&2; exit 1; }
    rm -rf "$DIR/var/cache/apt/archives"/*.deb "$DIR/var/lib/apt/lists"/*
    tar -C "$DIR" -c . | docker import - "$BASE" >/dev/null
    rm -f "$DIR.log"
fi

echo "wheelhouse: pip wheel of the project and its dependencies"
rm -f "$ROOT"/docker/wheelhouse/*.whl
# with the [cluster] extra: the same image runs the Dask scheduler and workers of compose's
# `cluster` profile
"$PYTHON" -m pip wheel --quiet --wheel-dir "$ROOT/docker/wheelhouse" "$ROOT[cluster]"

echo "image $IMAGE: from $BASE"
docker build --quiet --build-arg BASE="$BASE" -t "$IMAGE" -f "$ROOT/docker/Dockerfile" "$ROOT" >/dev/null
echo "image $IMAGE: built"
