#!/usr/bin/env bash
# Build the Debian package of walkerd for the walker's onboard PC (Debian 12): `make deb`.
#
#   deploy/build-deb.sh [--out DIR] [--wheel FILE] [--wheelhouse DIR] [--revision N]
#                       [--compress xz|gzip|zstd|none]
#
#   /opt/walkerd/venv                   walkerd and its dependencies (constraints.txt), in a
#                                       venv of Debian's /usr/bin/python3.11; no pip in it
#   /usr/bin/walkerd, walker-*          links to the venv's commands
#   /etc/walkerd/walkerd.yaml           the configuration (a conffile: dpkg keeps your edits)
#   /lib/systemd/system/walkerd.service
#   /lib/systemd/network/80-can0.network   (override it in /etc/systemd/network/)
#   /usr/lib/sysusers.d/walkerd.conf    the walkerd system user
#   /usr/share/doc/walkerd/             copyright, deployment.md
#   /usr/share/man/man1/, /usr/share/bash-completion/completions/, /usr/share/zsh/...
#                                       every command's man page and completions
#
# The venv is made from the wheel (deploy/build-wheel.sh; --wheel: a given one) and the
# pinned versions of constraints.txt (from the package index; --wheelhouse DIR: offline,
# from wheels in DIR), never from the checkout. Then it is moved to its final path: it is
# built under a staging root and every script's path rewritten to /opt/walkerd/venv (the
# bytecode is compiled for that path too). The maintainer scripts (deploy/debian/) create
# the user, enable walkerd.service and systemd-networkd and do not start anything;
# `systemctl start walkerd` (or a reboot) starts it. Version: pyproject's, Debian revision
# --revision (default 1). Needs dpkg-deb and python3.11-venv; runs as any user (files are
# owned by root in the package: dpkg-deb --root-owner-group). Prints the .deb's path last.
set -euo pipefail

SRC=$(cd "$(dirname "$0")/.." && pwd)
OUT=$SRC/dist
WHEEL=
WHEELHOUSE=
REVISION=1
COMPRESS=xz
DEB_PYTHON=/usr/bin/python3.11        # Debian 12's; the package depends on python3.11
BUILD_PY=${PYTHON:-$SRC/.venv/bin/python}   # runs the build steps (build, shtab, ...)
PREFIX=/opt/walkerd                   # fixed: walkerd.service names it
VENV=$PREFIX/venv

die() { echo "build-deb.sh: $*" >&2; exit 1; }
say() { echo "build-deb.sh: $*" >&2; }

while [ $# -gt 0 ]; do
  case $1 in
    --out) OUT=${2:?--out needs a folder}; shift 2 ;;
    --wheel) WHEEL=$(realpath "${2:?--wheel needs a file}"); shift 2 ;;
    --wheelhouse) WHEELHOUSE=$(cd "${2:?--wheelhouse needs a folder}" && pwd); shift 2 ;;
    --revision) REVISION=${2:?--revision needs a number}; shift 2 ;;
    --compress) COMPRESS=${2:?--compress needs a type}; shift 2 ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
done
command -v dpkg-deb >/dev/null || die "dpkg-deb not found (apt-get install dpkg)"
[ -x "$DEB_PYTHON" ] || die "$DEB_PYTHON not found (apt-get install python3.11)"
"$DEB_PYTHON" -c 'import ensurepip, venv' 2>/dev/null || die "apt-get install python3.11-venv"
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

WORK=$(mktemp -d "${TMPDIR:-/tmp}/walkerd-deb.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
ROOT=$WORK/root
umask 022

# 1. The wheel.
if [ -z "$WHEEL" ]; then
  say "building the wheel"
  WHEEL=$("$SRC/deploy/build-wheel.sh" --out "$WORK/dist" | tail -n1)
fi
[ -f "$WHEEL" ] || die "no wheel $WHEEL"

# 2. The venv, at the staging root, from the wheel and the constraints only.
say "making the venv"
"$DEB_PYTHON" -m venv "$ROOT$VENV"
pip=("$ROOT$VENV/bin/python" -m pip install --quiet --no-compile --no-warn-script-location
     --disable-pip-version-check --no-cache-dir -c "$SRC/constraints.txt")
if [ -n "$WHEELHOUSE" ]; then pip+=(--no-index --find-links "$WHEELHOUSE"); fi
"${pip[@]}" "$WHEEL"
"$ROOT$VENV/bin/python" -m pip uninstall --quiet --yes pip setuptools >/dev/null 2>&1 || true
rm -rf "$ROOT$VENV/bin"/[Aa]ctivate* "$ROOT$VENV/bin"/pip*
for d in "$ROOT$VENV"/lib/python3*/site-packages/walkerd-*.dist-info; do   # the build's path
  rm -f "$d/direct_url.json" && sed -i '/direct_url\.json/d' "$d/RECORD"
done

# 3. Moved to /opt/walkerd/venv: shebangs and pyvenv.cfg name the final path.
grep -rlI --null -F "$ROOT" "$ROOT$VENV/bin" "$ROOT$VENV/pyvenv.cfg" \
  | xargs -0 -r sed -i "s|$ROOT$VENV|$VENV|g"
left=$(grep -rlI -F "$ROOT" "$ROOT$VENV" || true)
[ -z "$left" ] || die "files still naming the staging root: $left"
"$DEB_PYTHON" -m compileall -q -s "$ROOT" -p / "$ROOT$VENV/lib" >/dev/null
export PYTHONDONTWRITEBYTECODE=1
site=$("$ROOT$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
data() {   # data FUNCTION [ARG]: a shipped file's path, from the installed package
  "$ROOT$VENV/bin/python" -c 'import sys; from walkerd import resources
print(getattr(resources, sys.argv[1])(*sys.argv[2:]))' "$@"
}
version=$("$ROOT$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("walkerd"))')
commit=$(head -n1 "$site/walkerd/_commit.txt" 2>/dev/null || true)

# 4. The configuration, the systemd files, the commands, the docs.
install -D -m 0644 "$(data default_config)" "$ROOT/etc/walkerd/walkerd.yaml"
install -D -m 0644 "$(data unit_file walkerd.service)" "$ROOT/lib/systemd/system/walkerd.service"
install -D -m 0644 "$(data unit_file 80-can0.network)" "$ROOT/lib/systemd/network/80-can0.network"
install -D -m 0644 "$(data unit_file walkerd.sysusers)" "$ROOT/usr/lib/sysusers.d/walkerd.conf"
install -d -m 0755 "$ROOT/usr/bin"
commands=$("$ROOT$VENV/bin/python" -c 'import importlib.metadata as m
print(" ".join(e.name for e in m.distribution("walkerd").entry_points if e.group == "console_scripts"))')
for c in $commands; do ln -s "$VENV/bin/$c" "$ROOT/usr/bin/$c"; done
doc=$ROOT/usr/share/doc/walkerd
install -D -m 0644 "$SRC/docs/deployment.md" "$doc/deployment.md"
{
  echo "Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/"
  echo "Upstream-Name: walkerd"
  echo
  echo "Files: *"
  echo "Copyright: walkerd developers"
  echo "License: MIT"
  sed 's/^$/./; s/^/ /' "$site/walkerd-$version.dist-info/licenses/LICENSE"
  echo
  echo "Files: opt/walkerd/venv/lib/*"
  echo "Copyright: the authors of each package (see its dist-info/)"
  echo "License: see each package's dist-info/ (numpy: BSD-3-Clause; cantools, python-can,"
  echo " structlog, PyYAML: MIT, Apache-2.0 or both)"
} >"$doc/copyright"
# Man pages and shell completions (walkerd.cli.manuals, from the commands' own parsers): a
# build step with the build venv's python (shtab and argparse-manpage, the test extra).
if "$BUILD_PY" -c 'import shtab, argparse_manpage, walkerd.cli.manuals' 2>/dev/null; then
  SOURCE_DATE_EPOCH=${SOURCE_DATE_EPOCH:-$(git -C "$SRC" log -1 --format=%ct 2>/dev/null \
    || date +%s)} "$BUILD_PY" -m walkerd.cli.manuals --out "$ROOT/usr/share" >/dev/null
  find "$ROOT/usr/share/man" -name '*.1' -exec gzip -9n {} +
else
  say "no man pages or completions: $BUILD_PY lacks shtab, argparse-manpage or walkerd.cli.manuals"
fi

# 5. The control files.
arch=$(dpkg --print-architecture)
debversion=$version-$REVISION
install -d -m 0755 "$ROOT/DEBIAN"
for s in preinst postinst prerm postrm; do
  install -m 0755 "$SRC/deploy/debian/$s" "$ROOT/DEBIAN/$s"
done
echo /etc/walkerd/walkerd.yaml >"$ROOT/DEBIAN/conffiles"
(cd "$ROOT" && find . -path ./DEBIAN -prune -o -path ./etc -prune -o -type f -printf '%P\0' \
  | LC_ALL=C sort -z | xargs -0 md5sum) >"$ROOT/DEBIAN/md5sums"
size=$(du -sk --exclude=DEBIAN "$ROOT" | cut -f1)
cat >"$ROOT/DEBIAN/control" <<EOF
Package: walkerd
Version: $debversion
Architecture: $arch
Maintainer: walkerd developers <walkerd@localhost>
Installed-Size: $size
Depends: python3.11, libc6 (>= 2.28), adduser | systemd (>= 252)
Recommends: systemd
Section: misc
Priority: optional
Description: controller daemon of a passive walk-assist robot
 walkerd steers a walker with two servo brakes by braking its rear wheels
 differently (tau = -K * wheel_speed), planning the gains by differential
 flatness. It talks to the walker's CAN bus (can0, set up by systemd-networkd)
 and runs as the systemd service walkerd.service, enabled but not started on
 installation. Built from walkerd ${version}${commit:+ (commit $commit)}.
EOF

deb=$OUT/walkerd_${debversion}_$arch.deb
say "packing $(basename "$deb") (${size} kB installed, $COMPRESS)"
dpkg-deb --root-owner-group -Z"$COMPRESS" --build "$ROOT" "$deb" >/dev/null
echo "$deb"
