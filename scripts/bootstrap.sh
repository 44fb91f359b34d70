#!/usr/bin/env bash
# Make .venv ready on a fresh Debian 12 machine: system packages (only those missing,
# through apt-get), then the virtual environment with swatchlab and its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
python3 -c 'import venv, ensurepip' 2>/dev/null || missing+=(python3-venv)
# Dr.Jit's LLVM backend needs libLLVM 16 or newer (Debian 12's default 15 aborts).
if ! compgen -G "/usr/lib/*/libLLVM*.so.1[6-9]*" >/dev/null && ! compgen -G "/usr/lib/*/libLLVM-1[6-9].so*" >/dev/null \
   && ! compgen -G "/usr/lib/*/libLLVM*.so.[2-9][0-9]*" >/dev/null; then
  missing+=(libllvm19)
fi
# The gallery's browser tests drive Debian's Chromium through Playwright (no browser download).
command -v chromium >/dev/null 2>&1 || missing+=(chromium)

if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "bootstrap: missing system packages: ${missing[*]}; run as root or: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
  echo "bootstrap: installing ${missing[*]} with apt-get" >&2
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
fi

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
touch .venv/.installed
