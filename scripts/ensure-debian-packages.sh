#!/usr/bin/env bash
# Install the Debian packages avhead needs (Qt offscreen, EGL rendering, QtMultimedia).
# As root with apt-get: installs what is missing. Otherwise: prints the exact command and
# carries on (the Python parts still install; Qt/rendering tests will say what is missing).
set -euo pipefail
packages=("$@")
if ! command -v dpkg-query >/dev/null 2>&1; then
  echo "avhead: not a Debian system; make sure these libraries are installed: ${packages[*]}" >&2
  exit 0
fi
missing=()
for pkg in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] && continue
  # a tool installed another way (npm bundled with NodeSource's nodejs) counts as present:
  # installing Debian's package over it would conflict
  [[ "$pkg" == "npm" ]] && command -v npm >/dev/null 2>&1 && continue
  missing+=("$pkg")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0
if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
  echo "avhead: installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "avhead: missing Debian packages; install them with:" >&2
  echo "    sudo apt-get install -y ${missing[*]}" >&2
fi
