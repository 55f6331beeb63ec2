# shellcheck shell=bash
# Shared set-up of scripts/run and scripts/test (sourced, not executed).
#
# Makes <repo>/.venv with the system python3 if it is missing, installs requirements.txt into it
# when that file changed, installs this package editable (C extension built in place) when its
# build inputs changed, and exports the environment the package runs in. A second run with
# nothing changed reinstalls nothing. Progress goes to stderr, so stdout stays the program's.
#
# Knobs: PIEZO_PYTHON (interpreter that makes the venv, default python3),
#        PIEZO_VENV (venv location, default <repo>/.venv).

set -euo pipefail

pmr_log() { printf '[piezo_motor_ros] %s\n' "$*" >&2; }
pmr_die() { printf '[piezo_motor_ros] ERROR: %s\n' "$*" >&2; exit 1; }

PMR_REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
PMR_VENV="${PIEZO_VENV:-${PMR_REPO}/.venv}"
PMR_VPY="${PMR_VENV}/bin/python"
PMR_MIN_PY='3.11'
# requirements.txt pins numpy 1.26.4 (Ubuntu 24.04's, as Jazzy uses it), which has no wheel
# for 3.13 and later: pip would try to build it from source there
PMR_MAX_PY='3.12'

pmr_sha() {
    # Hash of the named files' paths and contents; a missing file hashes as missing, so adding
    # or removing one counts as a change.
    local f
    for f in "$@"; do
        if [[ -f "$f" ]]; then
            printf '%s ' "${f#"${PMR_REPO}"/}"
            sha256sum < "$f"
        else
            printf '%s missing\n' "${f#"${PMR_REPO}"/}"
        fi
    done | sha256sum | cut -d' ' -f1
}

pmr_pip() {
    # pip minus the warning some pip configurations print for every package missing from a
    # local extra index; with pipefail the function returns pip's own exit status.
    "${PMR_VPY}" -m pip --disable-pip-version-check "$@" 2>&1 \
        | { grep -v -e 'is ignored: it is neither a file nor a directory' || true; } >&2
}

pmr_check_python() {
    local py="$1"
    command -v "$py" >/dev/null 2>&1 \
        || pmr_die "no '$py' on PATH: install Python >= ${PMR_MIN_PY} (Ubuntu: sudo apt install python3 python3-venv python3-dev build-essential), or set PIEZO_PYTHON"
    "$py" -c "import sys; sys.exit(0 if sys.version_info >= (${PMR_MIN_PY/./, }) else 1)" \
        || pmr_die "$("$py" -c 'import sys; print(sys.executable, sys.version.split()[0])') is too old: this package needs Python >= ${PMR_MIN_PY} (Ubuntu 24.04 ships 3.12); set PIEZO_PYTHON to a newer interpreter"
    "$py" -c "import sys; sys.exit(0 if sys.version_info[:2] <= (${PMR_MAX_PY/./, }) else 1)" \
        || pmr_die "$("$py" -c 'import sys; print(sys.executable, sys.version.split()[0])') is too new for the pip route: its pinned numpy 1.26.4 (requirements.txt) has wheels for Python ${PMR_MIN_PY} to ${PMR_MAX_PY} only; set PIEZO_PYTHON to a Python ${PMR_MIN_PY} or ${PMR_MAX_PY} interpreter"
    "$py" -c 'import venv, ensurepip' 2>/dev/null \
        || pmr_die "'$py' cannot make virtual environments (no venv/ensurepip module): on Ubuntu/Debian run: sudo apt install python3-venv"
}

pmr_check_compiler() {
    # The C extension piezo_motor_ros/_stepper.c needs a C compiler and Python.h; say so plainly
    # instead of letting the build fail with a compiler traceback.
    local cc_bin
    cc_bin="$("${PMR_VPY}" -c 'import sysconfig; print((sysconfig.get_config_var("CC") or "cc").split()[0])')"
    command -v "$cc_bin" >/dev/null 2>&1 || command -v cc >/dev/null 2>&1 \
        || pmr_die "no C compiler ('$cc_bin' or 'cc') for the extension piezo_motor_ros/_stepper.c: on Ubuntu/Debian run: sudo apt install build-essential"
    "${PMR_VPY}" -c 'import os, sys, sysconfig; sys.exit(0 if os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")) else 1)' \
        || pmr_die "no Python.h for $("${PMR_VPY}" -c 'import sys; print(sys.version.split()[0])'): on Ubuntu/Debian run: sudo apt install python3-dev"
}

pmr_minor() {
    "$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null || echo none
}

pmr_make_venv() {
    local py="${PIEZO_PYTHON:-python3}"
    # A venv whose interpreter no longer runs (system Python upgraded or removed) or whose
    # creation was interrupted is rebuilt from scratch.
    # The stamp holds the venv's own path: a moved clone gets a new venv, since a venv's
    # scripts name their interpreter by absolute path.
    if [[ -f "${PMR_VENV}/.pmr-venv-ok" && "$(cat "${PMR_VENV}/.pmr-venv-ok")" == "${PMR_VENV}" ]] \
            && "${PMR_VPY}" -c '' >/dev/null 2>&1; then
        # An explicit PIEZO_PYTHON of another minor version asks for a new venv.
        if [[ -z "${PIEZO_PYTHON:-}" ]] || [[ "$(pmr_minor "$py")" == "$(pmr_minor "${PMR_VPY}")" ]]; then
            return 0
        fi
        pmr_log "PIEZO_PYTHON=${PIEZO_PYTHON} is Python $(pmr_minor "$py"), ${PMR_VENV} has $(pmr_minor "${PMR_VPY}"): rebuilding it"
    fi
    pmr_check_python "$py"
    pmr_log "creating the virtual environment ${PMR_VENV} with $(command -v "$py") ($("$py" -c 'import sys; print(sys.version.split()[0])'))"
    rm -rf "${PMR_VENV:?}/bin" "${PMR_VENV:?}/lib" "${PMR_VENV:?}/lib64" "${PMR_VENV:?}/include" \
        "${PMR_VENV:?}/share" "${PMR_VENV:?}/pyvenv.cfg" "${PMR_VENV}/.pmr-venv-ok" \
        "${PMR_VENV}/.pmr-requirements.sha256" "${PMR_VENV}/.pmr-package.sha256"
    "$py" -m venv "${PMR_VENV}" || pmr_die "'$py -m venv ${PMR_VENV}' failed (Ubuntu/Debian: sudo apt install python3-venv)"
    printf '%s\n' "${PMR_VENV}" > "${PMR_VENV}/.pmr-venv-ok"
}

pmr_install_requirements() {
    local stamp="${PMR_VENV}/.pmr-requirements.sha256" want
    want="$(pmr_sha "${PMR_REPO}/requirements.txt")"
    if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
        pmr_log "dependencies: up to date (requirements.txt unchanged)"
        return 0
    fi
    pmr_log "dependencies: installing the pins of ${PMR_REPO}/requirements.txt into ${PMR_VENV} (first time: about a minute)"
    rm -f "${PMR_VENV}/.pmr-package.sha256"
    pmr_pip install -q -r "${PMR_REPO}/requirements.txt" \
        || pmr_die "installing requirements.txt failed (see pip's message above)"
    printf '%s\n' "$want" > "$stamp"
}

pmr_package_inputs() {
    # What the editable install depends on: the build files and the C sources (a new console
    # script means a changed setup.py; Python sources are used in place and need nothing).
    local f
    for f in setup.py setup.cfg package.xml; do printf '%s\n' "${PMR_REPO}/$f"; done
    for f in "${PMR_REPO}"/piezo_motor_ros/*.c "${PMR_REPO}"/piezo_motor_ros/*.h; do
        [[ -e "$f" ]] && printf '%s\n' "$f"
    done
    return 0
}

pmr_install_package() {
    local stamp="${PMR_VENV}/.pmr-package.sha256" want inputs
    mapfile -t inputs < <(pmr_package_inputs)
    # The repository path is part of it: the editable install points at the sources by path.
    want="$(pmr_sha "${inputs[@]}")-$(printf '%s' "${PMR_REPO}" | sha256sum | cut -c1-16)"
    if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]] && pmr_extension_present >/dev/null; then
        pmr_log "package: up to date (editable install of ${PMR_REPO}; $(pmr_extension_present))"
        return 0
    fi
    pmr_check_compiler
    pmr_log "package: installing ${PMR_REPO} editable into ${PMR_VENV}, building the C extension in place"
    # No build isolation: the pinned setuptools in the venv builds it, with nothing downloaded.
    pmr_pip install -q --no-build-isolation --no-deps --use-pep517 -e "${PMR_REPO}" \
        || pmr_die "building/installing the package failed (see the compiler or pip message above)"
    pmr_extension_present >/dev/null \
        || pmr_die "the editable install did not build piezo_motor_ros/_stepper in place"
    pmr_link_executables
    printf '%s\n' "$want" > "$stamp"
    pmr_log "package: built $(pmr_extension_present)"
}

pmr_extension_present() {
    local so
    for so in "${PMR_REPO}"/piezo_motor_ros/_stepper*.so; do
        if [[ -f "$so" ]]; then
            printf '%s\n' "${so#"${PMR_REPO}"/}"
            return 0
        fi
    done
    return 1
}

# The editable install leaves data_files out, so the venv prefix gets what a colcon
# --symlink-install would give: the ament index marker, share/piezo_motor_ros (links to the source
# files) and the executables in lib/piezo_motor_ros. Then ament_index_python finds the package
# and its config through AMENT_PREFIX_PATH, as on the ROS route.
pmr_link_share() {
    local share="${PMR_VENV}/share/piezo_motor_ros" name
    mkdir -p "${PMR_VENV}/share/ament_index/resource_index/packages" "$share"
    : > "${PMR_VENV}/share/ament_index/resource_index/packages/piezo_motor_ros"
    for name in package.xml config launch; do
        if [[ -e "${PMR_REPO}/$name" ]]; then
            ln -sfn "${PMR_REPO}/$name" "$share/$name"
        fi
    done
}

pmr_link_executables() {
    local libdir="${PMR_VENV}/lib/piezo_motor_ros" name
    mkdir -p "$libdir"
    find "$libdir" -maxdepth 1 -type l -delete
    while read -r name; do
        [[ -n "$name" && -x "${PMR_VENV}/bin/$name" ]] && ln -sfn "${PMR_VENV}/bin/$name" "$libdir/$name"
    done < <("${PMR_VPY}" -c 'from importlib.metadata import distribution
for ep in distribution("piezo_motor_ros").entry_points:
    if ep.group == "console_scripts":
        print(ep.name)')
    return 0
}

pmr_setup() {
    command -v sha256sum >/dev/null 2>&1 || pmr_die "sha256sum (coreutils) is needed"
    mkdir -p "${PMR_VENV}"
    # One set-up at a time per venv (scripts/run and scripts/test started together).
    local lock_fd
    exec {lock_fd}> "${PMR_VENV}/.pmr.lock"
    if command -v flock >/dev/null 2>&1; then
        flock "$lock_fd"
    fi
    pmr_log "repository: ${PMR_REPO}"
    pmr_make_venv
    pmr_log "virtual environment: ${PMR_VENV} ($("${PMR_VPY}" -c 'import sys; print("Python", sys.version.split()[0])'))"
    pmr_install_requirements
    pmr_install_package
    pmr_link_share
    exec {lock_fd}>&-

    export VIRTUAL_ENV="${PMR_VENV}"
    export PATH="${PMR_VENV}/bin:${PATH}"
    # ament_index_python finds the message packages of the ROS wheels, and this package, here.
    export AMENT_PREFIX_PATH="${PMR_VENV}${AMENT_PREFIX_PATH:+:${AMENT_PREFIX_PATH}}"
    unset PYTHONHOME
    if [[ -n "${ROS_DISTRO:-}" ]]; then
        pmr_log "note: a ROS ${ROS_DISTRO} installation is sourced in this shell; these scripts use the ROS wheels in ${PMR_VENV}. For the ROS route see README (colcon build)."
    fi
}
