#!/usr/bin/env bash
# Build every firmware example, run it under QEMU and check it against the host build bit for bit.
#
#   bash firmware_examples/run_all.sh [--header PATH] [--targets cortex-m4f-an386,riscv32-virt]
#
# Policy header: --header PATH, else the golden header data/tenet_policy.h (written by
# tenet-export; README.md says how to regenerate it). The engine is tenet.codegen.mcu, so python3
# must be the project's environment (pip install -e .). Installs nothing: a missing toolchain is
# reported with the Debian package to install, and the exit status is non-zero.
# Exit status: 0 all targets OK, 1 a mismatch or a failed build/run, 2 bad usage or missing tools.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if ! command -v python3 >/dev/null 2>&1; then
    echo "run_all.sh: error: python3 not found: install with \`apt-get install -y python3\`" >&2
    exit 2
fi
if ! python3 -c "import tenet.codegen.mcu" >/dev/null 2>&1; then
    echo "run_all.sh: error: python3 cannot import tenet.codegen.mcu: activate the project's environment" \
         "(or install it with \`pip install -e .\` from the checkout)" >&2
    exit 2
fi
exec python3 -m tenet.codegen.mcu --firmware-dir "$here" "$@"
