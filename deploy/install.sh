#!/usr/bin/env bash
# Install walkerd on the walker's onboard PC (Debian 12, systemd), as root:
#
#   sudo deploy/install.sh [--wheelhouse DIR] [--no-start]
#
#   /opt/walkerd/venv                 the package, in its own venv (Debian's python3)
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
set -euo pipefail

SRC=$(cd "$(dirname "$0")/.." && pwd)
PREFIX=/opt/walkerd                    # fixed: walkerd.service names it
VENV=$PREFIX/venv
PYTHON=${PYTHON:-/usr/bin/python3}
WHEELHOUSE=
START=1

die() { echo "install.sh: $*" >&2; exit 1; }
say() { echo "install.sh: $*"; }

while [ $# -gt 0 ]; do
  case $1 in
    --wheelhouse) WHEELHOUSE=$(cd "${2:?--wheelhouse needs a folder}" && pwd); shift 2 ;;
    --no-start) START=; shift ;;
    -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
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

RUNNING=
[ -d /run/systemd/system ] && RUNNING=1   # systemd is PID 1 (not in a chroot or image)

# 1. The user, from the sysusers.d file (useradd where systemd-sysusers is missing).
install -D -m 0644 "$SRC/systemd/walkerd.sysusers" /usr/lib/sysusers.d/walkerd.conf
if command -v systemd-sysusers >/dev/null; then
  systemd-sysusers /usr/lib/sysusers.d/walkerd.conf
elif ! getent passwd walkerd >/dev/null; then
  useradd --system --user-group --home-dir /nonexistent --no-create-home \
    --shell /usr/sbin/nologin --comment "walkerd braking controller" walkerd
fi
getent passwd walkerd >/dev/null || die "could not create the walkerd user"

# 2. The package, in a fresh venv (an earlier one is replaced whole).
say "installing walkerd into $VENV"
rm -rf "$VENV"
"$PYTHON" -m venv "$VENV"
pip=("$VENV/bin/python" -m pip install --quiet --no-warn-script-location
     --disable-pip-version-check --no-cache-dir)
if [ -n "$WHEELHOUSE" ]; then
  "${pip[@]}" --no-index --find-links "$WHEELHOUSE" walkerd
else
  "${pip[@]}" "$SRC"
fi
"$VENV/bin/walkerd" --help >/dev/null || die "the installed walkerd does not start"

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
"$VENV/bin/walkerd" check-config /etc/walkerd/walkerd.yaml

# 4. The units and the docs.
install -D -m 0644 "$SRC/systemd/walkerd.service" /etc/systemd/system/walkerd.service
install -D -m 0644 "$SRC/systemd/80-can0.network" /etc/systemd/network/80-can0.network
install -D -m 0644 "$SRC/docs/deployment.md" "$PREFIX/share/doc/deployment.md"
if command -v systemd-analyze >/dev/null; then
  out=$(systemd-analyze verify /etc/systemd/system/walkerd.service 2>&1) \
    || die "systemd-analyze verify walkerd.service: $out"
  [ -z "$out" ] || say "systemd-analyze verify: $out"
fi

# 5. Enable (and start): networkd for can0, then walkerd.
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
say "done: $("$VENV/bin/python" -c 'import importlib.metadata as m; print("walkerd", m.version("walkerd"))')"
