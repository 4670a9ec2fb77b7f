#!/usr/bin/env bash
# The project's test suite (slow tests included, but for those marked host_line) against the newest LeRobot
# line (0.7.x) on Python 3.13.
#
# LeRobot 0.5+ needs Python >= 3.12; this Debian 12 machine has 3.11. So this script builds (once) a
# Debian trixie chroot (Python 3.13) with a venv holding that LeRobot + the ALOHA simulation stack,
# then copies the checkout under test into it and runs pytest there with that venv (or, after `--`, a command).
#
# Usage (as root):   .ci/lerobot_latest.sh [REPO_CHECKOUT] [-- COMMAND [ARG...]]
#   REPO_CHECKOUT   default: the repository this script is in
#   -- COMMAND      run COMMAND in the copy of the checkout, with the venv first on PATH, HF_HUB_OFFLINE=1 and
#                   MUJOCO_GL=egl, instead of the suite and the package check (e.g. an experiment plan on the
#                   newest LeRobot); exits with its status. Other environment variables: `-- env NAME=VALUE ...`
# Environment:
#   LEROBOT_LATEST_ROOT   the chroot (default /var/cache/lerobot-meat/trixie); must lie outside the checkout
#   LEROBOT_LATEST_REBUILD=1   rebuild the chroot even if it is complete
#   DEBIAN_MIRROR         debootstrap's mirror (default: the first Debian archive in this machine's apt sources,
#                         else debootstrap's own default)
#   PYTEST_ARGS           extra pytest arguments (default none); a -m in them replaces PYTEST_MARKERS'
#   PYTEST_MARKERS        pytest's -m expression, no single quotes (default "not host_line": pyproject.toml's
#                         markers say why; set it empty for every test)
#   PYTEST_WORKERS        pytest-xdist workers (default 2, as `make test`)
#   PACKAGE_CHECK=0       skip .ci/package_check.sh after the suite (default: run it)
#   LEROBOT_LATEST_BIND   with a COMMAND: host directories (absolute, ':'-separated; made if missing) bound at the
#                         same paths inside, for outputs that must outlive the copy (the next run replaces it);
#                         each one's place inside must be absent or an empty directory, reached through no symlink
#
# Re-running is safe: stale mounts under the root are unmounted first; a root without the completion
# marker (an interrupted build) is removed and rebuilt from scratch; a complete one is reused and only
# the test step runs. Exits with pytest's status, then the package check's (or with the command's).
set -euo pipefail
{ # one compound command: bash parses all of it first, so editing this file mid-run cannot break the run

START=$SECONDS
log() { printf '[lerobot-latest %5ds] %s\n' "$((SECONDS - START))" "$*"; }
die() { log "ERROR: $*" >&2; exit 2; }

[[ $(id -u) -eq 0 ]] || die "needs root (debootstrap, chroot, mount)"

SCRIPT_REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
REPO_ARG=$SCRIPT_REPO
if [[ $# -gt 0 && $1 != -- ]]; then REPO_ARG=${1:-$SCRIPT_REPO}; shift; fi
COMMAND=()
if [[ $# -gt 0 ]]; then
    [[ $1 == -- ]] || die "after the checkout only '-- COMMAND [ARG...]' may follow, got '$1'"
    shift
    [[ $# -gt 0 ]] || die "'--' must be followed by the command to run"
    COMMAND=("$@")
fi
REPO=$(cd "$REPO_ARG" && pwd -P)
[[ -f $REPO/pyproject.toml ]] || die "$REPO has no pyproject.toml: not the plugin's checkout"
ROOT=$(realpath -m "${LEROBOT_LATEST_ROOT:-/var/cache/lerobot-meat/trixie}")
[[ $ROOT != / && $ROOT == /*/* ]] || die "refusing LEROBOT_LATEST_ROOT=$ROOT"
for r in "$REPO" "$SCRIPT_REPO"; do
    case "$ROOT/" in "$r"/*) die "LEROBOT_LATEST_ROOT ($ROOT) must not lie inside the checkout $r" ;; esac
done
# The mirror this machine's apt already uses (deb822 `URIs:` or one-line `deb URL suite`), never a host named here.
host_debian_mirror() {
    local f
    for f in /etc/apt/sources.list.d/*.sources; do
        [[ -f $f ]] && awk '/^URIs:/ { for (i = 2; i <= NF; i++) if ($i !~ /security/) print $i }' "$f"
    done
    if [[ -f /etc/apt/sources.list ]]; then
        awk '$1 == "deb" { u = ($2 ~ /^\[/ ? $3 : $2); if (u !~ /security/) print u }' /etc/apt/sources.list
    fi
    return 0
}
MIRROR=${DEBIAN_MIRROR:-$(host_debian_mirror | sed -n 1p)}
MARKER=$ROOT/.lerobot-meat-complete
OWNED=$ROOT/.lerobot-meat-owned  # written before debootstrap: only a directory with it is ever removed
VENV=/opt/lerobot-venv           # inside the chroot
WORK=/work/lerobot_policy_meat   # inside the chroot: the copy of the checkout under test
BINDS=()
if [[ -n ${LEROBOT_LATEST_BIND:-} ]]; then
    [[ ${#COMMAND[@]} -gt 0 ]] || die "LEROBOT_LATEST_BIND is for '-- COMMAND' only: the suite binds nothing"
    IFS=: read -r -a given <<<"$LEROBOT_LATEST_BIND"
    for b in "${given[@]}"; do
        [[ $b == /* && $b != *..* ]] ||
            die "LEROBOT_LATEST_BIND: '$b' is not an absolute path without '..'"
        b=$(realpath -m -- "$b")  # '//x/', '/x/.' and host symlinks resolved before the checks below
        [[ $b != / ]] || die "LEROBOT_LATEST_BIND: '/' cannot be bound"
        for inside in "$ROOT" "$WORK" "$VENV"; do
            case "$b/" in "$inside"/*) die "LEROBOT_LATEST_BIND: '$b' lies inside $inside" ;; esac
            case "$inside/" in "$b"/*) die "LEROBOT_LATEST_BIND: '$b' holds $inside" ;; esac
        done
        BINDS+=("$b")
    done
fi

# ---- what the chroot holds (its hash is in the marker: changing any of this rebuilds the chroot) ------------
APT_PACKAGES=(
    python3 python3-venv python3-dev gcc g++ ca-certificates git
    libegl1 libgl1 libgles2 libglib2.0-0
    # MuJoCo's MUJOCO_GL=egl on a CPU: glvnd's libEGL needs Mesa's EGL vendor library and its software
    # (llvmpipe) driver; without --install-recommends neither comes with libegl1.
    libegl-mesa0 libgl1-mesa-dri
)
# The LeRobot line under test: the next line is added here (and in pyproject.toml's markers), nowhere else.
# 0.7's extras are spelled with dashes; `evaluation` = PyAV for lerobot-eval, `remote` = Zenoh for
# lerobot-policy-server / --inference.type=remote, `peft` for LoRA. `aloha` is left out: see below.
LEROBOT_SPEC='lerobot[training,core-scripts,dataset,evaluation,diffusion,remote,peft]>=0.7,<0.8'
# dm-control 1.0.41 declares `labmaze`, which has no Python 3.13 wheel and does not build from source. labmaze is
# only imported by dm_control.locomotion (maze arenas); gym-aloha uses dm_control.mujoco, dm_control.rl.control
# and dm_control.suite, which never import it (checked below: `import labmaze` fails, the ALOHA tasks still
# step and render). So gym-aloha and dm-control are installed with --no-deps and their other runtime
# dependencies by name (gym-aloha's declared deps are dm-control, gymnasium, imageio[ffmpeg] and mujoco).
SIM_NO_DEPS=(gym-aloha==0.1.5 dm-control==1.0.41)
SIM_DEPS=(
    mujoco==3.8.1 protobuf absl-py dm-env dm-tree glfw lxml pyopengl pyparsing scipy requests tqdm
    setuptools 'imageio[ffmpeg]' gymnasium
)
# The plugin's own runtime dependencies and the dev tools the suite uses (pip resolves the plugin's declared
# dependencies again when it installs the checkout below; these make the cached venv hold them already).
PLUGIN_DEPS=(matplotlib scikit-learn tqdm psutil pyyaml scipy pytest pytest-xdist ruff build twine)
# The optional extras the suite tests (kitchen, metaworld, robomimic, lite6, ray; their pins as in
# pyproject.toml), with MuJoCo held at the simulation stack's version: robosuite's range would otherwise move it.
EXTRA_DEPS=(gymnasium-robotics==1.4.2 'minari[hdf5]==0.5.4' metaworld==3.0.0 robosuite==1.5.1
    'opencv-python<5' xarm-python-sdk==1.18.4 'ray[default]>=2.40' mujoco==3.8.1)
SPEC_HASH=$(printf '%s\n' 1 "${APT_PACKAGES[@]}" "$LEROBOT_SPEC" "${SIM_NO_DEPS[@]}" "${SIM_DEPS[@]}" \
    "${PLUGIN_DEPS[@]}" "${EXTRA_DEPS[@]}" | sha256sum | cut -c1-16)

# ---- mounts --------------------------------------------------------------------------------------------------
mounts_under_root() {  # everything mounted at or below $ROOT, the latest mounted first
    awk -v r="$ROOT" '$5 == r || index($5, r "/") == 1 { print $5 }' /proc/self/mountinfo | tac
}
unmount_all() {
    local m
    mounts_under_root | while read -r m; do
        umount "$m" 2>/dev/null || umount -l "$m" || log "WARNING: could not unmount $m"
    done
}
bind() {  # bind <host path> <path inside the chroot>
    mkdir -p "$ROOT$2"
    mountpoint -q "$ROOT$2" || mount --bind "$1" "$ROOT$2"
}
mount_all() {
    bind /proc /proc
    bind /dev /dev                 # not recursive: /dev/pts and /dev/shm are bound on their own
    bind /dev/pts /dev/pts
    bind /dev/shm /dev/shm         # torch multiprocessing / torchrun's gloo use POSIX shared memory
    if ! mountpoint -q "$ROOT/sys"; then  # read-only: lscpu (joblib/loky's core count) reads it
        bind /sys /sys
        mount -o remount,bind,ro "$ROOT/sys"
    fi
}
cleanup() {
    local rc=$?
    unmount_all
    exit "$rc"
}

# Run a command in the chroot with a clean environment: none of the host's pip settings (its find-links and
# its /etc/xdg/pip torch cap are for Python 3.11 and this machine's disk) leak in.
in_chroot() {
    local pass=()
    local v
    for v in OPENBLAS_CORETYPE OPENBLAS_L2_SIZE CI TERM; do [[ -n ${!v:-} ]] && pass+=("$v=${!v}"); done
    chroot "$ROOT" /usr/bin/env -i HOME=/root LANG=C.UTF-8 LC_ALL=C.UTF-8 \
        PATH="$VENV/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin" \
        DEBIAN_FRONTEND=noninteractive PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_DEFAULT_TIMEOUT=180 \
        SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt REQUESTS_CA_BUNDLE=/etc/ssl/certs/ca-certificates.crt \
        ${pass[@]+"${pass[@]}"} "$@"
}
copy_host_config() {  # DNS, hosts, and this machine's CA bundle (its registry access goes through it)
    cp -L /etc/resolv.conf "$ROOT/etc/resolv.conf"
    cp -L /etc/hosts "$ROOT/etc/hosts"
    mkdir -p "$ROOT/etc/ssl/certs"
    cp -L /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
}

mkdir -p "$(dirname "$ROOT")"
exec 9>"$ROOT.lock"
flock -n 9 || die "another run holds $ROOT.lock"
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
unmount_all  # stale mounts of an interrupted run
# What is still mounted would be removed below as if it were the chroot's own files (a bind of the same disk
# passes `rm --one-file-system`): stop instead.
[[ -z $(mounts_under_root) ]] || die "still mounted under $ROOT, not touching it: $(mounts_under_root | xargs)"

log "repository under test: $REPO ($(git -C "$REPO" rev-parse --short HEAD 2>/dev/null || echo 'not git'))"
log "chroot: $ROOT"

# ---- build (or reuse) ----------------------------------------------------------------------------------------
if [[ -f $MARKER && ${LEROBOT_LATEST_REBUILD:-0} != 1 ]] && grep -qx "spec=$SPEC_HASH" "$MARKER"; then
    log "reusing the complete chroot (built $(sed -n 's/^built=//p' "$MARKER"))"
    sed 's/^/    /' "$MARKER"
    copy_host_config
    mount_all
else
    if [[ -e $ROOT ]]; then
        [[ -f $OWNED || -z $(ls -A "$ROOT") ]] ||
            die "$ROOT exists but was not made by this script (no $(basename "$OWNED")): not removing it"
        log "removing the incomplete or outdated chroot"
        rm -rf --one-file-system "$ROOT"
    fi
    declare -A PHASE
    if ! command -v debootstrap >/dev/null; then
        log "installing debootstrap on the host"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
    fi

    t=$SECONDS
    mkdir -p "$ROOT"
    touch "$OWNED"
    log "debootstrap --variant=minbase trixie (mirror: ${MIRROR:-the default})"
    debootstrap --variant=minbase trixie "$ROOT" ${MIRROR:+"$MIRROR"} >"$ROOT.debootstrap.log" 2>&1 ||
        { tail -20 "$ROOT.debootstrap.log"; die "debootstrap failed (log: $ROOT.debootstrap.log)"; }
    PHASE[debootstrap]=$((SECONDS - t))
    log "debootstrap done in ${PHASE[debootstrap]}s"

    t=$SECONDS
    copy_host_config
    mount_all
    log "apt-get install ${APT_PACKAGES[*]}"
    in_chroot apt-get update -qq
    in_chroot apt-get install -y -qq --no-install-recommends "${APT_PACKAGES[@]}" >/dev/null
    in_chroot apt-get clean
    copy_host_config  # the ca-certificates package rewrote the bundle
    # pip in the chroot trusts this machine's CA bundle (as the host's pip config does), nothing else of it.
    printf '[global]\ncert = /etc/ssl/certs/ca-certificates.crt\ntimeout = 180\n' >"$ROOT/etc/pip.conf"
    PHASE[apt]=$((SECONDS - t))
    log "apt done in ${PHASE[apt]}s ($(in_chroot python3 --version))"

    pip() { in_chroot "$VENV/bin/python" -m pip "$@"; }
    t=$SECONDS
    log "venv $VENV; pip install $LEROBOT_SPEC (torch comes as PyPI's CUDA build: several GB)"
    in_chroot python3 -m venv "$VENV"
    pip install -q --upgrade pip 'setuptools>=77' wheel
    pip install -q "$LEROBOT_SPEC"
    PHASE[pip_lerobot]=$((SECONDS - t))
    log "lerobot + torch installed in ${PHASE[pip_lerobot]}s"

    t=$SECONDS
    log "pip install --no-deps ${SIM_NO_DEPS[*]}; then ${SIM_DEPS[*]}"
    pip install -q --no-deps "${SIM_NO_DEPS[@]}"
    pip install -q "${SIM_DEPS[@]}"
    log "pip install ${PLUGIN_DEPS[*]}"
    pip install -q "${PLUGIN_DEPS[@]}"
    log "pip install ${EXTRA_DEPS[*]}"
    pip install -q "${EXTRA_DEPS[@]}"
    PHASE[pip_sim_and_plugin_deps]=$((SECONDS - t))
    log "simulation stack and plugin deps installed in ${PHASE[pip_sim_and_plugin_deps]}s"
    log "pip check (dm-control's missing labmaze is expected):"
    pip check | sed 's/^/    /' || true

    t=$SECONDS
    log "smoke check: lerobot.datasets, no labmaze, gym-aloha steps and renders with MUJOCO_GL=egl"
    in_chroot env MUJOCO_GL=egl "$VENV/bin/python" - <<'EOF'
import importlib.util

import gymnasium as gym
import gym_aloha  # noqa: F401
import lerobot.datasets.lerobot_dataset  # noqa: F401  (needs lerobot[dataset])
import numpy as np

assert importlib.util.find_spec("labmaze") is None, "labmaze is installed after all"
for task in ("gym_aloha/AlohaInsertion-v0", "gym_aloha/AlohaTransferCube-v0"):
    env = gym.make(task, obs_type="pixels_agent_pos")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    top = obs["pixels"]["top"]
    assert top.shape == (480, 640, 3) and top.std() > 0, (top.shape, top.std())
    env.close()
print("    ALOHA tasks step and render without labmaze")
EOF
    PHASE[smoke]=$((SECONDS - t))

    versions=$(in_chroot "$VENV/bin/python" - <<'EOF'
import platform
from importlib.metadata import version

print("python=" + platform.python_version())
for name in ("lerobot", "torch", "torchvision", "gymnasium", "draccus", "numpy", "mujoco", "dm-control",
             "gym-aloha", "datasets", "huggingface-hub", "diffusers", "safetensors", "robosuite",
             "gymnasium-robotics", "minari", "ray", "xarm-python-sdk"):
    try:
        print(f"{name}={version(name)}")
    except Exception:
        print(f"{name}=absent")
EOF
)
    size=$(du -sh --one-file-system "$ROOT" | cut -f1)
    {
        echo "spec=$SPEC_HASH"
        echo "built=$(date -u +%Y-%m-%dT%H:%M:%SZ)"
        for k in debootstrap apt pip_lerobot pip_sim_and_plugin_deps smoke; do echo "seconds_$k=${PHASE[$k]}"; done
        echo "size=$size"
        echo "$versions"
    } >"$MARKER.tmp"
    mv "$MARKER.tmp" "$MARKER"  # written last: only a complete build has it
    log "chroot complete ($size):"
    sed 's/^/    /' "$MARKER"
fi

# ---- test ----------------------------------------------------------------------------------------------------
t=$SECONDS
log "copying $REPO into the chroot at $WORK (without .venv/ and caches)"
rm -rf --one-file-system "$ROOT$WORK" "$ROOT/tmp/pytest-of-root"  # the last run's tmp dirs stay until the next run
mkdir -p "$ROOT$WORK"
tar -C "$REPO" --exclude=./.venv --exclude='__pycache__' --exclude=.pytest_cache --exclude=.ruff_cache \
    --exclude='*.egg-info' --exclude=./outputs --exclude=./build --exclude=./dist -cf - . | tar -C "$ROOT$WORK" -xf -
# As a user installs it: with its declared dependencies resolved against the LeRobot already
# there (a wrong declaration fails here), without the `aloha` extra (labmaze; installed above by hand).
log "pip install -e . (dependencies resolved); pip check for lerobot-policy-meat:"
in_chroot sh -c "cd $WORK && $VENV/bin/python -m pip install -q --no-build-isolation -e ."
check=$(in_chroot "$VENV/bin/python" -m pip check || true)
if grep -i 'policy.meat' <<<"$check" | sed 's/^/    /'; then
    die "the plugin's declared dependencies are not met beside the LeRobot under test"
fi
echo "    (nothing missing)"
if [[ ${#COMMAND[@]} -gt 0 ]]; then
    dirty=$(git -C "$REPO" status --porcelain 2>/dev/null | wc -l)
    [[ $dirty -eq 0 ]] || log "WARNING: the copy holds $dirty uncommitted change(s) of $REPO"
    for b in "${BINDS[@]}"; do  # bound after the copy's removal above, so that removal never reaches them
        # checked before mkdir: a symlink inside (trixie's /var/run -> /run) would make mkdir create host dirs
        [[ $(realpath -m -- "$ROOT$b") == "$ROOT$b" ]] ||
            die "LEROBOT_LATEST_BIND: $b inside the chroot is reached through a symlink"
        mkdir -p "$b" "$ROOT$b"
        [[ -z $(ls -A "$ROOT$b") ]] ||
            die "LEROBOT_LATEST_BIND: $b inside the chroot is not empty: binding would hide it"
        bind "$b" "$b"
    done
    t=$SECONDS
    log "running in the chroot's copy: ${COMMAND[*]}${BINDS[0]:+ (bound: ${BINDS[*]})}"
    set +e
    in_chroot env HF_HUB_OFFLINE=1 MUJOCO_GL=egl sh -c 'cd "$1" && shift && exec "$@"' sh "$WORK" "${COMMAND[@]}"
    rc=$?
    set -e
    log "the command exited $rc after $((SECONDS - t))s"
    exit "$rc"
fi
PYTEST="python -m pytest -q -n ${PYTEST_WORKERS:-2} --dist loadfile --no-loadscope-reorder --durations=20 -m '${PYTEST_MARKERS-not host_line}' ${PYTEST_ARGS:-}"
log "HF_HUB_OFFLINE=1 MUJOCO_GL=egl $PYTEST"
set +e
in_chroot sh -c "cd $WORK && HF_HUB_OFFLINE=1 MUJOCO_GL=egl exec $VENV/bin/$PYTEST"
rc=$?
set -e
log "pytest exited $rc after $((SECONDS - t))s (tests of $(git -C "$REPO" rev-parse --short HEAD 2>/dev/null || echo '?'))"
[[ $rc -eq 0 ]] || exit "$rc"
if [[ ${PACKAGE_CHECK:-1} == 1 ]]; then
    t=$SECONDS
    log "the wheel beside this LeRobot: .ci/package_check.sh"
    in_chroot sh -c "cd $WORK && git config --global --add safe.directory $WORK && MUJOCO_GL=egl exec bash .ci/package_check.sh $VENV/bin/python $WORK"
    log "package check passed after $((SECONDS - t))s"
fi
exit 0
}
