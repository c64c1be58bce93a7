#!/usr/bin/env bash
# Idempotent setup, run by every make target that needs it: Debian packages (as root, or a message
# saying what to install), then .venv with the pinned Python packages.
set -euo pipefail
cd "$(dirname "$0")/../.."

APT_PKGS="gcc make valgrind kmod iproute2 can-utils user-mode-linux gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm clang libclang-rt-14-dev clang-tidy chromium"
missing=""
for p in $APT_PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing Debian packages:$missing"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: missing Debian packages:$missing" >&2
    echo "setup: run:  sudo apt-get install -y$missing   and then this command again" >&2
    exit 1
  fi
fi

PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null; then
  echo "setup: Python 3.11 or newer is needed ($PY is $("$PY" --version 2>&1))" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.flexjoint-requirements
if [ ! -f "$stamp" ] || ! cmp -s requirements.txt "$stamp"; then
  echo "setup: installing pinned Python packages into .venv"
  .venv/bin/pip install -q --disable-pip-version-check -r requirements.txt
  cp requirements.txt "$stamp"
fi
# The repo root on the venv's path, so host/ and sim_plant/ import from the work tree as they are.
site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
echo "$PWD" > "$site/flexjoint-worktree.pth"
# The console scripts of pyproject.toml's [project.scripts] (`flexjoint`, the CLI of `python -m host`)
# into .venv/bin, as pip writes an entry point's wrapper; from the work tree (the .pth above), so
# there is no build step and no copy to go stale.
.venv/bin/python - <<'PYEOF'
import os, sys, tomllib
from pathlib import Path
scripts = tomllib.loads(Path("pyproject.toml").read_text())["project"].get("scripts", {})
bindir = Path(".venv/bin")
for name, target in scripts.items():
    module, func = target.split(":")
    text = (f"#!{Path(sys.executable).absolute()}\n# written by host/scripts/setup.sh from pyproject.toml [project.scripts]\n"
            f"import sys\nfrom {module} import {func}\nif __name__ == '__main__':\n    sys.exit({func}())\n")
    path = bindir / name
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
        path.chmod(0o755)
PYEOF
