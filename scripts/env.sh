# shellcheck shell=bash
# Sourced by scripts/demo and scripts/test: makes sure the project-local
# Python environment exists (libtorch for tch comes from the torch wheel) and
# exports what cargo needs to build against it. Safe to source repeatedly.

selfsense_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
selfsense_venv="$selfsense_root/.venv"
selfsense_requirements="$selfsense_root/tests/python/requirements.txt"
selfsense_torch_version="2.13.0"

selfsense_die() {
    echo "selfsense setup: $*" >&2
    exit 1
}

# What a first install takes on disk: torch and its CUDA libraries unpacked
# into .venv, and pip's downloaded wheels in TMPDIR while it works
# (SELFSENSE_INSTALL_GB overrides the figure).
selfsense_install_gb="${SELFSENSE_INSTALL_GB:-10}"

# Dies unless the disk holding DIR (or its nearest existing parent) has GB
# gigabytes free; WHAT says what needs them and the message says what to do.
selfsense_need_space() {
    local dir="$1" gb="$2" what="$3" free_gb
    while [ ! -d "$dir" ]; do dir="$(dirname "$dir")"; done
    free_gb="$(python3 -c 'import shutil, sys; print(shutil.disk_usage(sys.argv[1]).free // 10**9)' "$dir" 2>/dev/null)" \
        || return 0
    [ "$free_gb" -ge "$gb" ] \
        || selfsense_die "the disk holding $dir has $free_gb GB free; $what needs about $gb GB there. Free some space (or point TMPDIR or CARGO_TARGET_DIR at a roomier disk), then rerun."
}

# Refuses to start an install that would fill the disk half-way through.
selfsense_check_space() {
    local dir
    for dir in "$selfsense_root" "${TMPDIR:-/tmp}"; do
        selfsense_need_space "$dir" "$selfsense_install_gb" \
            "installing torch $selfsense_torch_version (.venv and pip's downloads)"
    done
}

selfsense_ensure_python() {
    command -v python3 >/dev/null 2>&1 \
        || selfsense_die "python3 not found. Install Python 3.10 or newer with venv and pip (Debian: apt-get install python3 python3-venv python3-pip), then rerun."
    python3 -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)' \
        || selfsense_die "python3 is $(python3 --version 2>&1); torch $selfsense_torch_version needs Python 3.10 or newer. Install a newer python3, then rerun."
    if [ ! -x "$selfsense_venv/bin/python" ]; then
        echo "selfsense setup: creating $selfsense_venv" >&2
        python3 -m venv "$selfsense_venv" \
            || selfsense_die "python3 -m venv failed. Install the venv module (Debian: apt-get install python3-venv), delete .venv, then rerun."
    fi
    "$selfsense_venv/bin/python" -m pip --version >/dev/null 2>&1 \
        || selfsense_die "pip is missing from .venv. Install pip (Debian: apt-get install python3-pip), delete .venv, then rerun."
    local stamp="$selfsense_venv/.selfsense-requirements"
    if ! cmp -s "$selfsense_requirements" "$stamp"; then
        echo "selfsense setup: installing Python requirements (torch $selfsense_torch_version is a large download the first time)" >&2
        selfsense_check_space
        "$selfsense_venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$selfsense_requirements" \
            || selfsense_die "pip install -r tests/python/requirements.txt failed (see above). Check that PyPI is reachable and that the disks holding .venv and TMPDIR have about ${selfsense_install_gb} GB free (df -h), then rerun."
        cp "$selfsense_requirements" "$stamp"
    fi
    local found
    found="$("$selfsense_venv/bin/python" -c 'import torch; print(torch.__version__.split("+")[0])' 2>/dev/null)" \
        || selfsense_die "torch does not import from .venv. Run: .venv/bin/pip install torch==$selfsense_torch_version"
    [ "$found" = "$selfsense_torch_version" ] \
        || selfsense_die "found torch $found in .venv but tch 0.26 needs torch $selfsense_torch_version. Run: .venv/bin/pip install torch==$selfsense_torch_version"
    # The PyTorch half (python/, import name selfsense), editable, once per
    # change of its pyproject.toml.
    local package_stamp="$selfsense_venv/.selfsense-python-package"
    if ! cmp -s "$selfsense_root/python/pyproject.toml" "$package_stamp"; then
        echo "selfsense setup: installing the selfsense Python package (python/, editable)" >&2
        "$selfsense_venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -e "$selfsense_root/python" \
            || selfsense_die "pip install -e python failed (see above); it needs setuptools, which pip fetches from PyPI: check that PyPI is reachable, then rerun."
        cp "$selfsense_root/python/pyproject.toml" "$package_stamp"
    fi
}

selfsense_ensure_python
export VIRTUAL_ENV="$selfsense_venv"
export PATH="$selfsense_venv/bin:$PATH"
# torch-sys only checks that LIBTORCH_USE_PYTORCH is set, but cargo reruns
# its build script when the value changes: naming this checkout's .venv makes
# a build directory shared between clones (CARGO_TARGET_DIR) relink against
# the right libtorch instead of a path cached from another clone.
export LIBTORCH_USE_PYTORCH="$selfsense_venv"
export SELFSENSE_PYTHON="$selfsense_venv/bin/python"
