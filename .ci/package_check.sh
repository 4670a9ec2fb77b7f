#!/usr/bin/env bash
# The plugin as users install it: build the sdist and wheel, check them, install the wheel (not editable)
# into a fresh venv beside an installed LeRobot, and use it from outside the checkout.
#
# Usage: .ci/package_check.sh PYTHON [REPO_CHECKOUT]
#   PYTHON: the python of a venv that holds the LeRobot line under test, its simulation stack, `build` and
#   `twine` (the checkout may be installed there editable: the new venv does not see that install). The new
#   venv reuses that venv's packages through a path entry, so nothing is downloaded.
# Exits non-zero on the first failed check.
set -euo pipefail
PY=$(realpath -s "$1")
REPO=$(cd "${2:-$(dirname "$0")/..}" && pwd -P)
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
log() { printf '[package-check] %s\n' "$*"; }

log "building the sdist and wheel of $REPO with $("$PY" --version)"
# A clean copy of the tracked files: a build never sees stray files of the checkout (or writes into it).
git -C "$REPO" ls-files -z | (cd "$REPO" && xargs -0 tar -cf - --) | (mkdir -p "$WORK/src" && tar -C "$WORK/src" -xf -)
"$PY" -m build --no-isolation --sdist --wheel --outdir "$WORK/dist" "$WORK/src" >"$WORK/build.log" 2>&1 ||
    { tail -30 "$WORK/build.log"; exit 1; }
"$PY" -m twine check --strict "$WORK"/dist/*
WHEEL=$(ls "$WORK"/dist/*.whl)

log "Requires-Dist: the LeRobot line per Python version"
"$PY" - "$WHEEL" <<'EOF'
import sys
import zipfile

from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet

with zipfile.ZipFile(sys.argv[1]) as wheel:
    name = next(n for n in wheel.namelist() if n.endswith(".dist-info/METADATA"))
    metadata = wheel.read(name).decode()
requirements = [
    Requirement(line.split(":", 1)[1].strip()) for line in metadata.splitlines() if line.startswith("Requires-Dist:")
]
lines = {"3.10": ">=0.4.4,<0.5", "3.11": ">=0.4.4,<0.5", "3.12": ">=0.7,<0.8", "3.13": ">=0.7,<0.8"}
for python, line in lines.items():
    for extra in ("", "aloha", "async", "bench", "kitchen", "peft"):
        environment = {"python_version": python, "extra": extra}
        got = {
            r.specifier for r in requirements if r.name == "lerobot" and (r.marker is None or r.marker.evaluate(environment))
        }
        assert got == {SpecifierSet(line)}, f"Python {python} [{extra}]: lerobot {got}, expected {line}"
    print(f"    Python {python}: lerobot{line} with every extra")
EOF

log "a fresh venv beside the tested LeRobot, the wheel installed into it"
SITE=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
"$PY" -m venv "$WORK/venv"
SMOKE_SITE=$("$WORK/venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
# A plain path line: the tested venv's packages become importable, but its .pth files (the checkout's
# editable install among them) are not run, so the only lerobot_meat the new venv imports is the wheel's.
echo "$SITE" >"$SMOKE_SITE/tested_lerobot_packages.pth"
"$WORK/venv/bin/python" -m pip install -q --no-deps --ignore-installed "$WHEEL"

cd "$WORK"  # outside the checkout: nothing of it is on the path
log "every package file of the checkout is in the installed wheel; the plugin is found by LeRobot"
git -C "$REPO" ls-files src | sed 's|^src/||' >"$WORK/tracked.txt"
"$WORK/venv/bin/python" - "$WORK/tracked.txt" "$SMOKE_SITE" <<'EOF'
import sys
from importlib.metadata import distribution
from pathlib import Path

tracked, site = Path(sys.argv[1]).read_text().split(), Path(sys.argv[2])
missing = [name for name in tracked if not (site / name).is_file()]
assert not missing, f"not in the installed wheel: {missing}"
import lerobot_meat
import lerobot_policy_meat  # noqa: F401

assert Path(lerobot_meat.__file__).is_relative_to(site), lerobot_meat.__file__
assert Path(distribution("lerobot_policy_meat").locate_file("")).resolve() == site.resolve()
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class
from lerobot.utils.import_utils import register_third_party_plugins

register_third_party_plugins()
assert "meat" in PreTrainedConfig.get_known_choices()
assert get_policy_class("meat").__module__ == "lerobot_meat.modeling_meat"
print(f"    {len(tracked)} package files present; `meat` registered from {Path(lerobot_meat.__file__).parent}")
EOF

log "the wheel's commands: record 1 scripted episode, then lerobot-train MEAT for 2 steps"
BIN=$WORK/venv/bin
export HF_HUB_OFFLINE=1 MUJOCO_GL=${MUJOCO_GL:-egl}
read -ra TRACKING_OFF <<<"$("$BIN/python" -c 'from lerobot_meat.compat import tracking_off_flags; print(*tracking_off_flags())')"
"$BIN/lerobot-meat-scripted" --task=transfer_cube --dataset.num_episodes=1 --dataset.root="$WORK/data" \
    --cameras='[]' --environment_state=true >"$WORK/record.log" 2>&1 || { tail -30 "$WORK/record.log"; exit 1; }
"$BIN/python" -m lerobot.scripts.lerobot_train --policy.type=meat --dataset.repo_id=local/smoke \
    --dataset.root="$WORK/data" --policy.dim_model=32 --policy.n_heads=2 --policy.dim_feedforward=64 \
    --policy.n_encoder_layers=1 --policy.n_decoder_layers=1 --policy.n_vae_encoder_layers=1 \
    --policy.chunk_size=10 --policy.n_action_steps=10 --policy.pretrained_backbone_weights=null \
    --policy.device=cpu --policy.push_to_hub=false "${TRACKING_OFF[@]}" --steps=2 --save_freq=2 --batch_size=2 \
    --num_workers=0 --output_dir="$WORK/train" >"$WORK/train.log" 2>&1 || { tail -30 "$WORK/train.log"; exit 1; }
test -f "$WORK/train/checkpoints/000002/pretrained_model/model.safetensors"
grep -q '"type": "meat"' "$WORK/train/checkpoints/000002/pretrained_model/config.json"
log "ok: built, checked, installed from the wheel, trained 2 steps"
