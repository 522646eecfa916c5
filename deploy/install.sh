#!/usr/bin/env bash
# Install walkerd on the walker's onboard PC (Debian 12, systemd), as root:
#
#   sudo deploy/install.sh [--wheelhouse DIR] [--no-start]
#   sudo deploy/install.sh --rollback [--no-start]
#
#   /opt/walkerd/venv                 a link to the current venv, /opt/walkerd/venvs/<time>
#                                     (Debian's python3; versions of constraints.txt)
#   /opt/walkerd/venv.previous        a link to the one before (kept for --rollback)
#   /etc/walkerd/walkerd.yaml         the configuration (kept if present: the new one goes
#                                     to walkerd.yaml.new)
#   /etc/systemd/system/walkerd.service
#   /etc/systemd/network/80-can0.network
#   /usr/lib/sysusers.d/walkerd.conf  and the walkerd system user, created from it
#   /opt/walkerd/share/doc/           docs/deployment.md
#
# --wheelhouse DIR: install offline from wheels in DIR (walkerd's and its dependencies',
# made with `pip wheel . -w DIR`); otherwise the dependencies come from the package index.
# --no-start: enable only. Without a running systemd (a chroot, an image being built) the
# units are enabled and start at the next boot. The reverse: deploy/uninstall.sh.
# Atomic: the new venv is built and checked beside the old one and the link switched with one
# rename(2); a failure before that leaves the running installation as it was. Older venvs
# than the previous one are removed. --rollback switches back to the previous venv. For a
# source checkout; on the walker's PC the Debian package (make deb) is the usual way.
set -euo pipefail

SRC=$(cd "$(dirname "$0")/.." && pwd)
PREFIX=/opt/walkerd                    # fixed: walkerd.service names it
VENV=$PREFIX/venv                      # a link into $VENVS
VENVS=$PREFIX/venvs
PREVIOUS=$PREFIX/venv.previous
PYTHON=${PYTHON:-/usr/bin/python3}
WHEELHOUSE=
START=1
ROLLBACK=

die() { echo "install.sh: $*" >&2; exit 1; }
say() { echo "install.sh: $*"; }

while [ $# -gt 0 ]; do
  case $1 in
    --wheelhouse) WHEELHOUSE=$(cd "${2:?--wheelhouse needs a folder}" && pwd); shift 2 ;;
    --no-start) START=; shift ;;
    --rollback) ROLLBACK=1; shift ;;
    -h|--help) sed -n '2,24p' "$0"; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
done

[ "$(id -u)" -eq 0 ] || die "run as root"
[ -x "$PYTHON" ] || die "$PYTHON not found (apt-get install python3)"
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
  || die "walkerd needs Python >= 3.11 ($PYTHON is $("$PYTHON" -V 2>&1))"
"$PYTHON" -c 'import ensurepip, venv' 2>/dev/null \
  || die "$PYTHON has no venv module (apt-get install python3-venv)"
command -v systemctl >/dev/null || die "systemctl not found: walkerd runs under systemd"
[ -f "$SRC/pyproject.toml" ] && [ -f "$SRC/systemd/walkerd.service" ] \
  || die "$SRC is not a walkerd source tree"

if dpkg-query -W -f='${Status}' walkerd 2>/dev/null | grep -q 'install ok installed'; then
  die "the walkerd Debian package is installed: upgrade it with dpkg or apt instead"
fi

RUNNING=
[ -d /run/systemd/system ] && RUNNING=1   # systemd is PID 1 (not in a chroot or image)

switch_to() {   # switch_to NAME: point $VENV at $VENVS/NAME with one rename(2)
  ln -sfn "venvs/$1" "$PREFIX/venv.new"
  mv -Tf "$PREFIX/venv.new" "$VENV"
}
restart_if_running() {
  if [ -n "$RUNNING" ] && [ -n "$START" ]; then
    systemctl restart walkerd.service || say "walkerd did not start: journalctl -u walkerd"
  fi
}

if [ -n "$ROLLBACK" ]; then
  [ -L "$PREVIOUS" ] && [ -d "$PREVIOUS/" ] || die "no previous installation to roll back to"
  current=$(basename "$(readlink "$VENV")")
  previous=$(basename "$(readlink "$PREVIOUS")")
  "$VENVS/$previous/bin/walkerd" check-config /etc/walkerd/walkerd.yaml \
    || die "the previous walkerd rejects /etc/walkerd/walkerd.yaml: not rolled back"
  switch_to "$previous"
  ln -sfn "venvs/$current" "$PREFIX/venv.previous.new"
  mv -Tf "$PREFIX/venv.previous.new" "$PREVIOUS"
  restart_if_running
  say "rolled back to $("$VENV/bin/walkerd" --version 2>/dev/null || echo "$previous") ($previous)"
  exit 0
fi

# 1. The user, from the sysusers.d file (useradd where systemd-sysusers is missing).
install -D -m 0644 "$SRC/systemd/walkerd.sysusers" /usr/lib/sysusers.d/walkerd.conf
if command -v systemd-sysusers >/dev/null; then
  systemd-sysusers /usr/lib/sysusers.d/walkerd.conf
elif ! getent passwd walkerd >/dev/null; then
  useradd --system --user-group --home-dir /nonexistent --no-create-home \
    --shell /usr/sbin/nologin --comment "walkerd braking controller" walkerd
fi
getent passwd walkerd >/dev/null || die "could not create the walkerd user"

# 2. The package, in a new venv beside the current one (switched to in step 4).
install -d -m 0755 "$PREFIX" "$VENVS"
if [ -d "$VENV" ] && [ ! -L "$VENV" ]; then   # an installation of before the links
  mv -T "$VENV" "$VENVS/0-legacy" && switch_to 0-legacy
fi
NAME=$(date -u +%Y%m%dT%H%M%SZ)-$$
NEW=$VENVS/$NAME
trap 'rm -rf "$NEW"' EXIT                   # removed unless switched to
say "installing walkerd into $NEW"
"$PYTHON" -m venv "$NEW"
pip=("$NEW/bin/python" -m pip install --quiet --no-warn-script-location
     --disable-pip-version-check --no-cache-dir -c "$SRC/constraints.txt")
if [ -n "$WHEELHOUSE" ]; then
  "${pip[@]}" --no-index --find-links "$WHEELHOUSE" walkerd
else
  "${pip[@]}" "$SRC"
fi
"$NEW/bin/walkerd" --version >/dev/null || die "the new walkerd does not start"

# 3. The configuration: never overwrite an edited one.
install -d -m 0755 /etc/walkerd
if [ -e /etc/walkerd/walkerd.yaml ]; then
  if ! cmp -s "$SRC/config/walkerd.yaml" /etc/walkerd/walkerd.yaml; then
    install -m 0644 "$SRC/config/walkerd.yaml" /etc/walkerd/walkerd.yaml.new
    say "kept /etc/walkerd/walkerd.yaml; the shipped one is walkerd.yaml.new"
  fi
else
  install -m 0644 "$SRC/config/walkerd.yaml" /etc/walkerd/walkerd.yaml
fi
"$NEW/bin/walkerd" check-config /etc/walkerd/walkerd.yaml \
  || die "the new walkerd rejects /etc/walkerd/walkerd.yaml: the installed one is unchanged"

# 4. The switch: the current venv becomes the previous one, older ones go.
if [ -L "$VENV" ]; then
  ln -sfn "$(readlink "$VENV")" "$PREFIX/venv.previous.new"
  mv -Tf "$PREFIX/venv.previous.new" "$PREVIOUS"
fi
switch_to "$NAME"
trap - EXIT
keep_prev=$(basename "$(readlink "$PREVIOUS" 2>/dev/null || echo none)")
for d in "$VENVS"/*; do
  n=$(basename "$d")
  [ "$n" = "$NAME" ] || [ "$n" = "$keep_prev" ] || rm -rf "$d"
done

# 5. The units and the docs.
install -D -m 0644 "$SRC/systemd/walkerd.service" /etc/systemd/system/walkerd.service
install -D -m 0644 "$SRC/systemd/80-can0.network" /etc/systemd/network/80-can0.network
install -D -m 0644 "$SRC/docs/deployment.md" "$PREFIX/share/doc/deployment.md"
if command -v systemd-analyze >/dev/null; then
  out=$(systemd-analyze verify /etc/systemd/system/walkerd.service 2>&1) \
    || die "systemd-analyze verify walkerd.service: $out"
  [ -z "$out" ] || say "systemd-analyze verify: $out"
fi

# 6. Enable (and start): networkd for can0, then walkerd.
if [ -n "$RUNNING" ]; then
  systemctl daemon-reload
  systemctl enable --quiet systemd-networkd.service walkerd.service
  if [ -n "$START" ]; then
    systemctl restart systemd-networkd.service
    systemctl restart walkerd.service || say "walkerd did not start: journalctl -u walkerd"
  fi
else
  systemctl enable --quiet systemd-networkd.service walkerd.service
  say "systemd is not running here: the units start at the next boot"
fi
say "done: $("$VENV/bin/walkerd" --version) in $NEW"
