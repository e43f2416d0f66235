#!/usr/bin/env bash
# Creates (or reuses) the Python venv in .venv with the pinned referees: fmpy, libcosimpy,
# PythonFMU, pytest. Re-installs only when tests/python/requirements.txt changes.
set -euo pipefail
cd "$(dirname "$0")/.."
requirements=tests/python/requirements.txt
stamp=.venv/.requirements.sha256
want=$(sha256sum "$requirements" | cut -d' ' -f1)
if [ -x .venv/bin/python ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$requirements"
echo "$want" > "$stamp"
