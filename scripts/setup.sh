#!/usr/bin/env bash
# Create ./.venv with Python 3.12 and install twistopt with its test extras.
# Python 3.12 because jax 0.12 (pinned) is not published for 3.11 on PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
find_python() {
    for cand in python3.12 "$HOME"/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12; do
        if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; assert sys.version_info[:2]==(3,12)' 2>/dev/null; then
            echo "$cand"; return 0
        fi
    done
    return 1
}
PY=$(find_python) || { echo "setup: Python 3.12 not found (tried python3.12 and ~/.pyenv/versions/3.12*)" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
.venv/bin/python -m ipykernel install --sys-prefix --name python3 >/dev/null 2>&1 || true
