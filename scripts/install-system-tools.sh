#!/usr/bin/env bash
# Install the Debian packages used by the interoperability tests and benchmarks,
# if they are missing and we may install packages (root, or passwordless sudo).
#   dicom3tools: dciodvfy (DICOM IOD conformance)   dcmtk: dcmdump
#   nifti-bin:   nifti_tool                         elastix: transformix (elastix export test),
#                                                    elastix (benchmark baseline)
# and, from npm into the project's own git-ignored .tools/node/ (no root needed), the BIDS
# validator the PET tests run on the dataset they write (tests/io/test_bids.py):
#   bids-validator (npm, pinned)
set -uo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
BIDS_VALIDATOR_VERSION=1.15.0
bv="$here/.tools/node/node_modules/.bin/bids-validator"
if [ ! -x "$bv" ] || [ "$("$bv" --version 2>/dev/null)" != "$BIDS_VALIDATOR_VERSION" ]; then
  if command -v npm >/dev/null 2>&1; then
    mkdir -p "$here/.tools/node"
    npm install --prefix "$here/.tools/node" --no-audit --no-fund --loglevel=error \
      "bids-validator@$BIDS_VALIDATOR_VERSION" >/dev/null 2>&1 || {
      echo "install-system-tools: npm install bids-validator@$BIDS_VALIDATOR_VERSION failed" >&2; exit 1; }
  else
    echo "install-system-tools: npm not found; the BIDS validator test will skip" >&2
  fi
fi
need=()
command -v dciodvfy   >/dev/null 2>&1 || need+=(dicom3tools)
command -v dcmdump    >/dev/null 2>&1 || need+=(dcmtk)
command -v nifti_tool >/dev/null 2>&1 || need+=(nifti-bin)
command -v transformix >/dev/null 2>&1 || need+=(elastix)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ]; then SUDO=""; elif sudo -n true 2>/dev/null; then SUDO="sudo -n"; else
  echo "install-system-tools: cannot install ${need[*]} (not root); the tests that need them will skip" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null 2>&1 || true
$SUDO apt-get install -y -qq "${need[@]}" >/dev/null 2>&1 || {
  echo "install-system-tools: apt-get install ${need[*]} failed" >&2; exit 1; }
