# Sourced by scripts/demo and scripts/test: install fieldcal into the repository's own virtual
# environment .venv and put it first on PATH. A stock Debian 12 or Ubuntu 24.04 Python is
# "externally managed" (PEP 668): pip refuses to install into it, so everything goes in .venv.
#
# Usage: install_fieldcal SPEC    where SPEC is "." or ".[test]"; run from the repository root.
#
# The packages are the tested set, constraints.txt: the versions the test suite last passed with.
# With FIELDCAL_LATEST=1 (scripts/test --latest) they are the newest releases instead, in a
# virtual environment of their own, .venv-latest, so that the tested one is left as it is.

python_cmd=${PYTHON:-python3}
if [ "${FIELDCAL_LATEST:-0}" = 1 ]; then
    venv_dir=.venv-latest
else
    venv_dir=.venv
fi

fail() {
    echo "error: $*" >&2
    exit 2
}

# apt-get as root, or through sudo; returns non-zero when neither can be done.
apt_install() {
    command -v apt-get >/dev/null 2>&1 || return 1
    local sudo=()
    if [ "$(id -u)" != 0 ]; then
        command -v sudo >/dev/null 2>&1 || return 1
        # Without a terminal, sudo can only work when it needs no password.
        if [ -t 0 ]; then sudo=(sudo); else sudo=(sudo -n); fi
    fi
    echo "installing $* with apt-get (python3 cannot create a virtual environment without it)" >&2
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq >&2 &&
        "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >&2
}

# A usable .venv has a Python with pip; a half-created one (ensurepip missing) is replaced.
venv_usable() {
    [ -x "$venv_dir/bin/python" ] && "$venv_dir/bin/python" -m pip --version >/dev/null 2>&1
}

make_venv() {
    venv_error=$("$python_cmd" -m venv --clear "$venv_dir" 2>&1) && venv_usable
}

ensure_venv() {
    command -v "$python_cmd" >/dev/null 2>&1 ||
        fail "$python_cmd not found: install Python 3.11 or newer (Debian/Ubuntu: apt-get install python3 python3-venv)."
    "$python_cmd" -c 'import sys; sys.exit(sys.version_info < (3, 11))' ||
        fail "fieldcal needs Python 3.11 or newer; $python_cmd is $("$python_cmd" -V 2>&1). Set PYTHON=/path/to/python3.11."
    venv_usable && return 0
    echo "creating the virtual environment $venv_dir" >&2
    make_venv && return 0
    # (A bare ensurepip folder imports as an empty namespace package: ask for its bootstrap.)
    if "$python_cmd" -c 'import ensurepip; ensurepip.bootstrap' >/dev/null 2>&1; then
        rm -rf "$venv_dir"
        fail "$python_cmd -m venv $venv_dir failed: $(echo "$venv_error" | tail -n 1)"
    fi
    # Debian and Ubuntu ship venv's ensurepip in a separate package.
    local package
    package=python$("$python_cmd" -c 'import sys; print("%d.%d" % sys.version_info[:2])')-venv
    apt_install python3-venv "$package" && make_venv && return 0
    rm -rf "$venv_dir"
    fail "$python_cmd cannot create a virtual environment (no ensurepip): install python3-venv ($package), e.g. 'sudo apt-get install python3-venv', then run this script again."
}

# pip is skipped when this same install was already done for the current pyproject.toml and
# constraints.txt. The stamp of ".[test]" covers "." too. The newest releases are asked for on
# every run: that they may have changed is the point of --latest.
install_stamp() {
    cat pyproject.toml constraints.txt | cksum
}

stamp_current() {
    [ "${FIELDCAL_LATEST:-0}" != 1 ] && [ -f "$venv_dir/.fieldcal-installed-$1" ] &&
        [ "$(cat "$venv_dir/.fieldcal-installed-$1")" = "$(install_stamp)" ]
}

# pip's output, one line per package it collects and its last words, so that a first install
# (about two minutes) shows that it is moving; its errors in full.
pip_progress() {
    local line
    while IFS= read -r line; do
        case $line in
            Collecting*|Installing*|Successfully*|ERROR*|error*) echo "  $line" >&2 ;;
        esac
    done
}

install_fieldcal() {
    local spec=$1 name pins
    name=${spec#.}
    name=${name//[^a-z]/}
    name=${name:-base}
    ensure_venv
    if ! stamp_current "$name" && ! { [ "$name" = base ] && stamp_current test; }; then
        if [ "${FIELDCAL_LATEST:-0}" = 1 ]; then
            echo "installing fieldcal $spec with the newest releases of its dependencies into $venv_dir" >&2
            pins=(--upgrade --upgrade-strategy eager)
        else
            echo "installing fieldcal $spec with the tested versions (constraints.txt) into $venv_dir" >&2
            pins=(-c constraints.txt)
        fi
        local log status
        log=$(mktemp)
        set +e
        "$venv_dir/bin/python" -m pip install --disable-pip-version-check --progress-bar off \
            "${pins[@]}" -e "$spec" 2>&1 | tee "$log" | pip_progress
        status=${PIPESTATUS[0]}
        set -e
        if [ "$status" != 0 ]; then
            tail -n 20 "$log" >&2
            rm -f "$log"
            fail "pip could not install fieldcal $spec (exit $status): see its output above."
        fi
        rm -f "$log"
        install_stamp >"$venv_dir/.fieldcal-installed-$name"
    fi
    # Some tests run the `fieldcal` console script by name.
    PATH="$PWD/$venv_dir/bin:$PATH"
    VIRTUAL_ENV="$PWD/$venv_dir"
    export PATH VIRTUAL_ENV
    # Byte-compile once: an editable install leaves it to the first import, which some
    # environments (PYTHONDONTWRITEBYTECODE) never do, and every start-up then recompiles.
    "$venv_dir/bin/python" -m compileall -q src
}
