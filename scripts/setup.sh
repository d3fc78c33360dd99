#!/usr/bin/env bash
# Makes a fresh Debian machine ready for plannable: the Debian packages the
# build and headless rendering need, and the project virtualenv .venv/ with
# Meta-World, MuJoCo and the torch wheel whose libtorch the binary links.
# Idempotent: a second run checks and returns in about a second.
set -euo pipefail
cd "$(dirname "$0")/.."

debs=(g++ pkg-config libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 librsvg2-bin fonts-dejavu-core ffmpeg chromium-headless-shell)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

python=${PYTHON:-python3}
if ! "$python" -c 'import sys; sys.exit(sys.version_info[:2] < (3, 10))' 2>/dev/null; then
  echo "setup: $python is missing or older than 3.10; install CPython 3.11 or set PYTHON" >&2
  exit 2
fi
stamp=.venv/.plannable-setup
want=$(cat requirements.txt python/pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x .venv/bin/python ]; then
  exit 0
fi
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating the virtualenv .venv/"
  "$python" -m venv .venv
fi
echo "setup: installing Python packages into .venv/ (torch, metaworld, ...)"
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
# openpi's websocket client and server, the peers of crates/plannable-openpi's
# tests. --no-deps: openpi-client 0.1.2 pins numpy<2 (and pulls dm-tree)
# although its msgpack_numpy and websocket client work with the numpy 2.x
# installed above; their real needs (msgpack, numpy, websockets,
# typing_extensions) are in requirements.txt.
.venv/bin/python -m pip install -q --no-deps openpi-client==0.1.2 openpi-server==0.1.0
.venv/bin/python -m pip install -q --no-deps -e python
echo "$want" > "$stamp"
echo "setup: done"
