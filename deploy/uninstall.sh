#!/usr/bin/env bash
# Remove what deploy/install.sh installed, as root:
#
#   sudo deploy/uninstall.sh [--purge]
#
# Stops and disables walkerd.service, removes the units, the sysusers.d file and
# /opt/walkerd (every venv install.sh kept). /etc/walkerd (the configuration) and the walkerd user stay, unless --purge.
# systemd-networkd stays enabled (other links may need it).
set -euo pipefail

PREFIX=/opt/walkerd
PURGE=
die() { echo "uninstall.sh: $*" >&2; exit 1; }
say() { echo "uninstall.sh: $*"; }

while [ $# -gt 0 ]; do
  case $1 in
    --purge) PURGE=1; shift ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
done
[ "$(id -u)" -eq 0 ] || die "run as root"
if dpkg-query -W -f='${Status}' walkerd 2>/dev/null | grep -q 'install ok installed'; then
  die "walkerd is installed as a Debian package: apt remove walkerd (purge: apt purge walkerd)"
fi

if [ -d /run/systemd/system ]; then
  systemctl disable --now --quiet walkerd.service 2>/dev/null || true
else
  systemctl disable --quiet walkerd.service 2>/dev/null || true
fi
rm -f /etc/systemd/system/walkerd.service /etc/systemd/network/80-can0.network \
  /usr/lib/sysusers.d/walkerd.conf
rm -rf "$PREFIX"
[ -d /run/systemd/system ] && systemctl daemon-reload
if [ -n "$PURGE" ]; then
  rm -rf /etc/walkerd
  if getent passwd walkerd >/dev/null; then userdel walkerd; fi
  if getent group walkerd >/dev/null; then groupdel walkerd; fi
  say "removed walkerd, its configuration and its user"
else
  say "removed walkerd (kept /etc/walkerd and the walkerd user: --purge removes them)"
fi
