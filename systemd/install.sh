#!/usr/bin/env bash
# Install automata on the car's computer as the systemd service automata.service.
#
#   sudo systemd/install.sh                 install, or update what changed (run it again freely)
#   sudo systemd/install.sh --uninstall     remove it, keeping configs, recordings and the user
#   systemd/install.sh --dry-run ...        print every step, change nothing
#   systemd/install.sh --prefix DIR ...     install into DIR as if it were / (tests, images)
#
# What it puts where (each path below under --prefix when given):
#   /etc/sysusers.d/automata.conf       the service user `automata` (groups dialout, input),
#                                       created with systemd-sysusers
#   /opt/automata/venv                  a virtual environment with the project and its runtime
#                                       dependencies only: `pip install` without extras, no torch
#   /usr/local/bin/automata             a link to the venv's command, for the operator
#   /etc/automata/car.yaml              the car's config, copied from the shipped
#                                       ut_automata.yaml only when there is none (never
#                                       overwritten), with the shipped tracks in
#                                       /etc/automata/tracks/
#   /etc/systemd/system/automata.service, /etc/udev/rules.d/99-automata.rules
#   /var/lib/automata                   the service's state directory (recordings/)
# Then it reloads systemd and udev and enables the service. It does not start it: first put
# the devices' serial numbers into the udev rules (see 99-automata.rules).
#
# Idempotent: files are compared before they are copied, the user is created only if missing,
# and pip runs only when the project's source differs from what the venv was built from (a
# hash stored in the venv). A second run with nothing new changes nothing.
#
# With --prefix, nothing outside DIR is touched: systemd-sysusers and systemctl run in their
# --root= forms, and what needs the running system (daemon-reload, udevadm, chown) is printed
# as skipped. The venv's scripts then name DIR in their #! lines, so such a tree is for tests
# and inspection, not for copying onto a car.
#
# Options for the venv step (all of it can also run offline):
#   --from PATH               the project to install: a source tree (default: the one this
#                             script is in) or a wheel built with `pip wheel --no-deps .`
#   --python PY               the interpreter for the venv (default: python3; >= 3.10)
#   --system-site-packages    let the venv see the system's packages, such as JetPack's
#                             onnxruntime-gpu or numpy from apt
#   --no-deps                 install the project alone, without an index and without build
#                             isolation: for a car whose dependencies are already there (with
#                             --system-site-packages) and for tests, where a real install takes
#                             about a second instead of minutes
#   --skip-venv               leave the venv alone: update only the other steps (the unit, the
#                             rules, ...), and in tests of those steps
#   --config FILE             the config to install as car.yaml if none exists (default: the
#                             shipped ut_automata.yaml)
# An offline car can also take its wheels from a directory with pip's own variables:
#   PIP_NO_INDEX=1 PIP_FIND_LINKS=/path/to/wheels sudo -E systemd/install.sh
set -euo pipefail

SCRIPT_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
SOURCE_TREE=$(cd "$SCRIPT_DIR/.." && pwd)

PREFIX=""
DRY_RUN=0
UNINSTALL=0
FROM="$SOURCE_TREE"
PYTHON=python3
SYSTEM_SITE=0
NO_DEPS=0
SKIP_VENV=0
CONFIG_SOURCE=""

usage() {
    sed -n '2,/^set -euo pipefail/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//'
}

die() {
    printf 'install.sh: error: %s\n' "$*" >&2
    exit 1
}

while (($#)); do
    case "$1" in
        --prefix) PREFIX=${2:?--prefix needs a directory}; shift 2 ;;
        --prefix=*) PREFIX=${1#*=}; shift ;;
        --dry-run) DRY_RUN=1; shift ;;
        --uninstall) UNINSTALL=1; shift ;;
        --from) FROM=${2:?--from needs a path}; shift 2 ;;
        --from=*) FROM=${1#*=}; shift ;;
        --python) PYTHON=${2:?--python needs an interpreter}; shift 2 ;;
        --python=*) PYTHON=${1#*=}; shift ;;
        --system-site-packages) SYSTEM_SITE=1; shift ;;
        --no-deps) NO_DEPS=1; shift ;;
        --skip-venv) SKIP_VENV=1; shift ;;
        --config) CONFIG_SOURCE=${2:?--config needs a file}; shift 2 ;;
        --config=*) CONFIG_SOURCE=${1#*=}; shift ;;
        -h | --help) usage; exit 0 ;;
        *) die "unknown option: $1 (see --help)" ;;
    esac
done

[[ $FROM == /* ]] || FROM="$PWD/$FROM"
if [[ -n $PREFIX ]]; then
    [[ $PREFIX == /* ]] || PREFIX="$PWD/$PREFIX"
    PREFIX=${PREFIX%/}
    [[ -n $PREFIX ]] || die "--prefix / is the running system: leave --prefix out"
fi
[[ -n $PREFIX || $DRY_RUN == 1 || $EUID == 0 ]] || die "run as root (or with --prefix/--dry-run)"

# Paths on the target, and where they are written now.
UNIT_NAME=automata.service
VENV=/opt/automata/venv
ETC_DIR=/etc/automata
CONFIG=$ETC_DIR/car.yaml
UNIT_PATH=/etc/systemd/system/$UNIT_NAME
RULES_PATH=/etc/udev/rules.d/99-automata.rules
SYSUSERS_PATH=/etc/sysusers.d/automata.conf
STATE_DIR=/var/lib/automata
COMMAND_LINK=/usr/local/bin/automata
STAMP=$VENV/.automata-install

CHANGED_SYSTEMD=0
CHANGED_UDEV=0

say() { printf '%s\n' "$*"; }

quoted() {
    local out="" arg
    for arg in "$@"; do out+="$(printf '%q' "$arg") "; done
    printf '%s' "${out% }"
}

# Run a command, or only print it with --dry-run.
run() {
    if ((DRY_RUN)); then
        say "would run: $(quoted "$@")"
    else
        say "run: $(quoted "$@")"
        "$@"
    fi
}

# A step that needs the running system: skipped (and printed) under --prefix.
run_on_system() {
    if [[ -n $PREFIX ]]; then
        say "skipped (--prefix is not the running system): $(quoted "$@")"
    else
        run "$@"
    fi
}

# Copy SRC to the target path DEST with MODE unless it is already there, byte for byte.
# Prints what happened; returns 0 if the file changed (or would), 1 if it was up to date.
put_file() {
    local src=$1 dest=$PREFIX$2 mode=$3
    if [[ -f $dest ]] && cmp -s "$src" "$dest"; then
        if [[ $(stat -c %a "$dest") == "${mode#0}" ]]; then
            say "unchanged: $dest"
            return 1
        fi
    fi
    if ((DRY_RUN)); then
        say "would install: $dest (from $src, mode $mode)"
    else
        install -D -m "$mode" "$src" "$dest"
        say "installed: $dest"
    fi
    return 0
}

make_dir() {
    local dest=$PREFIX$1 mode=$2
    if [[ -d $dest ]]; then
        say "unchanged: $dest/"
    elif ((DRY_RUN)); then
        say "would create: $dest/ (mode $mode)"
    else
        install -d -m "$mode" "$dest"
        say "created: $dest/"
    fi
}

remove_path() {
    local dest=$PREFIX$1
    if [[ ! -e $dest && ! -L $dest ]]; then
        say "already absent: $dest"
    elif ((DRY_RUN)); then
        say "would remove: $dest"
    else
        rm -rf -- "$dest"
        say "removed: $dest"
    fi
}

# The identity of what would be installed: a hash of the wheel, or of the source tree's files
# that go into the distribution, plus the venv options that change what pip installs.
source_hash() {
    {
        printf 'system-site=%s no-deps=%s\n' "$SYSTEM_SITE" "$NO_DEPS"
        if [[ -f $FROM ]]; then
            sha256sum <"$FROM"
        else
            (
                cd "$FROM"
                find pyproject.toml README.md automata firmware_protocol -type f \
                    -not -path '*/__pycache__/*' -not -name '*.pyc' -print0 2>/dev/null |
                    LC_ALL=C sort -z | xargs -0 sha256sum
            )
        fi
    } | sha256sum | cut -d' ' -f1
}

# The user and its group memberships, as systemd-sysusers writes them (system users live in
# the files, whatever else NSS is configured to ask).
user_exists() {
    local group
    grep -q '^automata:' "$PREFIX/etc/passwd" 2>/dev/null || return 1
    for group in dialout input; do
        grep -Eq "^$group:[^:]*:[^:]*:(.*,)?automata(,|\$)" "$PREFIX/etc/group" 2>/dev/null || return 1
    done
}

step_user() {
    say "== user automata"
    if put_file "$SCRIPT_DIR/automata.sysusers" "$SYSUSERS_PATH" 0644; then :; fi
    if user_exists; then
        say "unchanged: user automata, in groups dialout and input"
        return
    fi
    command -v systemd-sysusers >/dev/null || die "systemd-sysusers not found (systemd >= 215)"
    # Creates only what is missing; the groups dialout and input exist on Ubuntu already.
    if [[ -n $PREFIX ]]; then
        run systemd-sysusers --root="$PREFIX" "$(basename "$SYSUSERS_PATH")"
    else
        run systemd-sysusers "$SYSUSERS_PATH"
    fi
}

step_state_dir() {
    say "== state directory"
    make_dir "$STATE_DIR" 0750
    # systemd also fixes the owner when the service starts (StateDirectory=); owning it now
    # lets `automata collect` run as the service user before the service ever ran.
    run_on_system chown automata:automata "$STATE_DIR"
}

step_venv() {
    say "== virtual environment $PREFIX$VENV"
    if ((SKIP_VENV)); then
        say "skipped (--skip-venv): $PREFIX$VENV"
        return
    fi
    [[ -e $FROM ]] || die "--from $FROM: no such file or directory"
    if [[ -x $PREFIX$VENV/bin/python ]]; then
        say "unchanged: $PREFIX$VENV (exists)"
    else
        local venv_args=()
        ((SYSTEM_SITE)) && venv_args+=(--system-site-packages)
        run "$PYTHON" -m venv "${venv_args[@]}" "$PREFIX$VENV"
    fi
    local want have=""
    want=$(source_hash)
    [[ -f $PREFIX$STAMP ]] && have=$(<"$PREFIX$STAMP")
    if [[ $want == "$have" ]]; then
        say "unchanged: the project in $PREFIX$VENV (built from the same source)"
        return
    fi
    local pip=("$PREFIX$VENV/bin/python" -m pip --disable-pip-version-check)
    # No cache: nothing is written outside the venv, which is what --prefix promises.
    local install_args=(install --no-cache-dir)
    ((NO_DEPS)) && install_args+=(--no-deps --no-index --no-build-isolation)
    # The same version number can hold different code (a rebuilt checkout): take it out
    # first, so pip cannot answer "already satisfied".
    if ((DRY_RUN)); then
        say "would run: $(quoted "${pip[@]}" uninstall --yes automata-ikd) (if installed)"
    elif "${pip[@]}" show --quiet automata-ikd >/dev/null 2>&1; then
        run "${pip[@]}" uninstall --yes --quiet automata-ikd
    fi
    run "${pip[@]}" "${install_args[@]}" "$FROM"
    if ((DRY_RUN)); then
        say "would write: $PREFIX$STAMP"
    else
        printf '%s\n' "$want" >"$PREFIX$STAMP"
        say "wrote: $PREFIX$STAMP"
    fi
}

step_command_link() {
    say "== command"
    local dest=$PREFIX$COMMAND_LINK target=$VENV/bin/automata
    # The link names the target path, so it is right on the car whatever --prefix was.
    if [[ -L $dest && $(readlink "$dest") == "$target" ]]; then
        say "unchanged: $dest -> $target"
    elif [[ -e $dest || -L $dest ]]; then
        say "left alone: $dest exists and is not this install's link"
    elif ((DRY_RUN)); then
        say "would link: $dest -> $target"
    else
        mkdir -p "$(dirname "$dest")"
        ln -s "$target" "$dest"
        say "linked: $dest -> $target"
    fi
}

# Where a shipped file is: in the installed package when the venv has it there (what actually
# runs), else in the source tree. SUBPATH is relative to the package, e.g. configs/x.yaml.
shipped() {
    local site
    for site in "$PREFIX$VENV"/lib/python3*/site-packages/automata; do
        if [[ -e $site/$1 ]]; then
            printf '%s' "$site/$1"
            return
        fi
    done
    printf '%s' "$SOURCE_TREE/automata/$1"
}

step_config() {
    say "== config $PREFIX$CONFIG"
    local tracks src rewrite=0
    tracks=$(shipped tracks)
    if [[ -n $CONFIG_SOURCE ]]; then
        src=$CONFIG_SOURCE
    else
        src=$(shipped configs/ut_automata.yaml)
        # The shipped config names its route relative to automata/configs/ (../tracks/...);
        # installed, the tracks sit beside it in /etc/automata/tracks/.
        rewrite=1
    fi
    if [[ -d $tracks ]]; then
        local track
        for track in "$tracks"/*.yaml; do
            [[ -f $track ]] || continue
            if [[ -e $PREFIX$ETC_DIR/tracks/$(basename "$track") ]]; then
                say "kept: $PREFIX$ETC_DIR/tracks/$(basename "$track") (never overwritten)"
            else
                put_file "$track" "$ETC_DIR/tracks/$(basename "$track")" 0644 || true
            fi
        done
    fi
    if [[ -e $PREFIX$CONFIG ]]; then
        say "kept: $PREFIX$CONFIG (never overwritten; the shipped one is $src)"
        return
    fi
    [[ -f $src ]] || die "no config to install: $src does not exist (use --config FILE)"
    if ((DRY_RUN)); then
        say "would install: $PREFIX$CONFIG (from $src$( ((rewrite)) && printf ', route paths to %s/tracks/' "$ETC_DIR"))"
        return
    fi
    local tmp
    tmp=$(mktemp)
    if ((rewrite)); then
        sed -e 's#\.\./tracks/#tracks/#g' "$src" >"$tmp"
    else
        cp "$src" "$tmp"
    fi
    install -D -m 0644 "$tmp" "$PREFIX$CONFIG"
    rm -f "$tmp"
    say "installed: $PREFIX$CONFIG (from $src)"
}

step_check_config() {
    say "== check the config"
    if ((NO_DEPS || DRY_RUN || SKIP_VENV)) || [[ -n $PREFIX ]]; then
        # Only the running system's venv has every dependency and the real paths.
        say "skipped: automata check-config $CONFIG (needs the installed dependencies on the running system)"
        return
    fi
    local out
    if ! out=$("$VENV/bin/automata" check-config "$CONFIG" 2>&1); then
        printf '%s\n' "$out" >&2
        die "$CONFIG does not validate; edit it, then run this script again"
    fi
    say "ok: $CONFIG validates"
}

step_unit_and_rules() {
    say "== unit and udev rules"
    if put_file "$SCRIPT_DIR/$UNIT_NAME" "$UNIT_PATH" 0644; then CHANGED_SYSTEMD=1; fi
    if put_file "$SCRIPT_DIR/99-automata.rules" "$RULES_PATH" 0644; then CHANGED_UDEV=1; fi
}

step_reload() {
    say "== reload"
    if ((CHANGED_SYSTEMD)); then
        run_on_system systemctl daemon-reload
    else
        say "unchanged: no systemd reload needed"
    fi
    if ((CHANGED_UDEV)); then
        run_on_system udevadm control --reload
        # Apply the rules to devices already plugged in, so the symlinks appear now.
        run_on_system udevadm trigger --action=add --subsystem-match=tty --subsystem-match=input
    else
        say "unchanged: no udev reload needed"
    fi
}

step_enable() {
    say "== enable"
    if [[ -L $PREFIX/etc/systemd/system/multi-user.target.wants/$UNIT_NAME ]]; then
        say "unchanged: $UNIT_NAME is enabled"
    elif [[ -n $PREFIX ]]; then
        run systemctl --root="$PREFIX" enable "$UNIT_NAME"
    else
        run systemctl enable "$UNIT_NAME"
    fi
}

install_all() {
    step_user
    step_state_dir
    step_venv
    step_command_link
    step_config
    step_check_config
    step_unit_and_rules
    step_reload
    step_enable
    say "== done"
    say "next: put the serial numbers into $RULES_PATH, reload udev, check $CONFIG, then"
    say "  systemctl start automata && journalctl -u automata -f"
    # Never restarted from here: the car may be driving on the old version right now.
    say "a running service keeps the old version until: systemctl restart automata"
}

uninstall_all() {
    say "== disable"
    if [[ -n $PREFIX ]]; then
        if [[ -e $PREFIX$UNIT_PATH ]]; then
            run systemctl --root="$PREFIX" disable "$UNIT_NAME"
        else
            say "already absent: $PREFIX$UNIT_PATH"
        fi
    elif [[ -e $UNIT_PATH ]]; then
        # Stopping brakes the car and releases the motor (SIGTERM) before the files go.
        run systemctl disable --now "$UNIT_NAME"
    else
        say "already absent: $UNIT_PATH"
    fi
    say "== remove"
    remove_path "$UNIT_PATH"
    remove_path "$RULES_PATH"
    remove_path "$SYSUSERS_PATH"
    if [[ -L $PREFIX$COMMAND_LINK && $(readlink "$PREFIX$COMMAND_LINK") == "$VENV/bin/automata" ]]; then
        remove_path "$COMMAND_LINK"
    else
        say "already absent: $PREFIX$COMMAND_LINK (or not this install's)"
    fi
    remove_path /opt/automata
    say "== reload"
    run_on_system systemctl daemon-reload
    run_on_system udevadm control --reload
    say "== kept"
    say "kept: $PREFIX$ETC_DIR (configs, tracks, models)"
    say "kept: $PREFIX$STATE_DIR (recordings)"
    # The recordings belong to this uid; a new user could get another one.
    say "kept: the user automata (owns the recordings; remove with: userdel automata)"
}

if ((DRY_RUN)); then
    say "dry run: nothing is changed"
fi
if ((UNINSTALL)); then
    uninstall_all
else
    install_all
fi
