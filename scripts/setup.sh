#!/usr/bin/env bash
# Create (or refresh) the project's virtual environment in .venv with everything the demo and tests need.
#
# Idempotent: re-running is a no-op while pyproject.toml is unchanged. Needs Python >= 3.12 (LeRobot 0.6.1);
# it takes `python3.12` from PATH or from pyenv. Every wheel is kept in a wheelhouse ($WHEELHOUSE, default
# ~/.cache/lerobot-depth-wm/wheels) and installed from there, so a second clean clone (CI) installs the ~3 GB
# torch build from disk instead of the network. (pip's own HTTP cache is not relied upon: some package
# mirrors mark their responses uncacheable.)
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
WHEELHOUSE=${WHEELHOUSE:-$HOME/.cache/lerobot-depth-wm/wheels}
export PIP_DISABLE_PIP_VERSION_CHECK=1

usable() { command -v "$1" >/dev/null 2>&1 && "$1" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; }

pyenv_python() {  # newest installed pyenv version matching $1 (a regex), as a path
    command -v pyenv >/dev/null 2>&1 || return 0
    local version
    version=$(pyenv versions --bare 2>/dev/null | grep -E "$1" | sort -V | tail -n 1 || true)
    [ -z "$version" ] || echo "$(pyenv root)/versions/$version/bin/python3"
}

find_python() {
    # Prefer 3.12 (what LeRobot 0.6.1 is tested with), from PATH or pyenv, then any newer 3.x.
    local candidate
    for candidate in "${PYTHON:-}" python3.12 "$(pyenv_python '^3\.12(\.[0-9]+)?$')" \
                     python3.13 "$(pyenv_python '^3\.1[3-9](\.[0-9]+)?$')"; do
        if [ -n "$candidate" ] && usable "$candidate"; then command -v "$candidate"; return; fi
    done
    echo "ERROR: Python >= 3.12 not found (LeRobot 0.6.1 needs it). Install it (e.g. 'pyenv install 3.12')" \
         "or point PYTHON=/path/to/python3.12 at one, then re-run $0." >&2
    exit 1
}

without_notices() {  # drop pip's notices about this machine's unused local index folders
    grep -v "^WARNING: Location '.*' is ignored" || true
}

pip_() {
    "$VENV/bin/python" -m pip "$@" 2>&1 | without_notices
}

if [ ! -x "$VENV/bin/python" ]; then
    PY=$(find_python)
    echo "Creating $VENV with $PY ($("$PY" --version))"
    "$PY" -m venv "$VENV"
fi

stamp="$VENV/.installed-$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -f "$stamp" ]; then
    echo "Installing lerobot-depth-wm and its dependencies into $VENV (torch is ~3 GB the first time; cached after)"
    mkdir -p "$WHEELHOUSE"
    offline_install() {  # from the wheelhouse alone, so the install itself never touches the network
        "$VENV/bin/python" -m pip install --quiet --progress-bar off --no-index --find-links "$WHEELHOUSE" \
            -e '.[dev]' >"$VENV/.install.log" 2>&1
    }
    # A wheelhouse that already holds everything installs at once (the index is not even asked, ~1 min
    # saved); otherwise fetch what it lacks (files already there are not downloaded again) and install.
    if ! offline_install; then
        pip_ download --quiet --progress-bar off --dest "$WHEELHOUSE" \
            --find-links "$WHEELHOUSE" '.[dev]' 'setuptools>=69'
        offline_install || { without_notices <"$VENV/.install.log" >&2; exit 1; }
    fi
    rm -f "$VENV/.install.log"
    rm -f "$VENV"/.installed-*
    touch "$stamp"
fi
echo "Environment ready: $VENV ($("$VENV/bin/python" --version))"
