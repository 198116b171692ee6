#!/usr/bin/env bash
# Installs the Debian packages the build and the tests need, when missing and running as root.
# Idempotent: does nothing when every package is present.
set -euo pipefail
PKGS="build-essential pkg-config libosmesa6-dev libegl-dev libegl1-mesa-dev libgl1-mesa-dri libgles-dev
libglfw3-dev libopenexr-dev openexr libcjson-dev libstb-dev libpng-dev xvfb xauth clang libclang-rt-14-dev python3-venv
espeak-ng libespeak-ng-dev ffmpeg"
missing=""
for p in $PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" != 0 ]; then
  echo "install-deps: missing Debian packages:$missing" >&2
  echo "install-deps: run as root, or: sudo apt-get install$missing" >&2
  exit 1
fi
echo "install-deps: installing$missing" >&2
export DEBIAN_FRONTEND=noninteractive DEBCONF_NOWARNINGS=yes
# Another apt (unattended upgrades, a second build) may hold the lock: wait for it, then retry.
apt() {
  local err; err=$(mktemp)
  for try in $(seq 1 60); do
    if apt-get -o DPkg::Lock::Timeout=600 "$@" 2>"$err"; then rm -f "$err"; return 0; fi
    if ! grep -qi "lock" "$err"; then cat "$err" >&2; rm -f "$err"; return 1; fi
    echo "install-deps: apt is busy (another apt-get holds its lock), retrying in 5 s" >&2; sleep 5
  done
  cat "$err" >&2; rm -f "$err"; return 1
}
apt update -qq
apt install -y -qq --no-install-recommends $missing >/dev/null
