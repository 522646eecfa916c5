#!/usr/bin/env bash
# Build walkerd's sdist and wheel (`make wheel`), self-contained: the scenarios, the default
# configuration, the systemd files and the C codec are package data (walkerd/resources.py).
#
#   deploy/build-wheel.sh [--out DIR] [--python PY]     (default: dist/, .venv/bin/python)
#
# Builds from a copy of the tree (git's tracked and untracked-but-not-ignored files in a
# checkout), never in it, with walkerd/_commit.txt written there: the commit `--version`
# shows (`git rev-parse --short HEAD`, `-dirty` when the tree has changes). The wheel is built
# from the sdist (python -m build), so a file missing from the sdist fails here. Prints the
# wheel's path last.
set -euo pipefail

SRC=$(cd "$(dirname "$0")/.." && pwd)
OUT=$SRC/dist
PY=${PYTHON:-$SRC/.venv/bin/python}

die() { echo "build-wheel.sh: $*" >&2; exit 1; }

while [ $# -gt 0 ]; do
  case $1 in
    --out) OUT=${2:?--out needs a folder}; shift 2 ;;
    --python) PY=${2:?--python needs an interpreter}; shift 2 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
done
"$PY" -c 'import build' 2>/dev/null || die "$PY has no 'build' module (make setup installs it)"
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

STAGE=$(mktemp -d "${TMPDIR:-/tmp}/walkerd-build.XXXXXX")
trap 'rm -rf "$STAGE"' EXIT

# 1. The tree, copied (symbolic links stay links: walkerd/data/* point at the top folders).
if git -C "$SRC" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  (cd "$SRC" && git ls-files -z --cached --others --exclude-standard \
    | while IFS= read -r -d '' f; do
        case $f in dist/*|out/*) continue ;; esac   # earlier builds, outputs
        if [ -e "$f" ] || [ -L "$f" ]; then printf '%s\0' "$f"; fi
      done \
    | tar --null -T - -cf -) | tar -xf - -C "$STAGE"
  commit=$(git -C "$SRC" rev-parse --short HEAD 2>/dev/null || true)
  if [ -n "$commit" ] && [ -n "$(git -C "$SRC" status --porcelain 2>/dev/null)" ]; then
    commit=$commit-dirty
  fi
else   # an unpacked sdist
  (cd "$SRC" && tar --exclude=./.venv --exclude=./out --exclude=./dist --exclude=./build \
    -cf - .) | tar -xf - -C "$STAGE"
  commit=$(head -n1 "$SRC/walkerd/_commit.txt" 2>/dev/null || true)
fi
rm -f "$STAGE/walkerd/_commit.txt"
if [ -n "$commit" ]; then echo "$commit" >"$STAGE/walkerd/_commit.txt"; fi

# 2. sdist, then the wheel from it.
"$PY" -m build --sdist --wheel --outdir "$STAGE/dist" "$STAGE" >"$STAGE/build.log" 2>&1 \
  || { cat "$STAGE/build.log" >&2; die "python -m build failed"; }
version=$("$PY" -c 'import sys, tomllib; print(tomllib.load(open(sys.argv[1], "rb"))["project"]["version"])' "$STAGE/pyproject.toml")
# (a platform wheel: walkerd.control._replan is compiled, walkerd/control/_replan.c)
wheel=$(ls "$STAGE"/dist/walkerd-"$version"-*.whl 2>/dev/null | head -n1)
[ -n "$wheel" ] && [ -f "$wheel" ] || die "no wheel in $STAGE/dist (see the build log above)"
"$PY" -c 'import sys, zipfile; sys.exit(not any(n.startswith("walkerd/control/_replan") and n.endswith(".so") for n in zipfile.ZipFile(sys.argv[1]).namelist()))' \
  "$wheel" || die "the wheel lacks the compiled walkerd/control/_replan"
for need in walkerd/data/scenarios/s-shape.yaml walkerd/data/config/walkerd.yaml \
    walkerd/data/systemd/walkerd.service firmware_protocol/c/walker.c firmware_protocol/walker.dbc; do
  "$PY" -c 'import sys, zipfile; sys.exit(sys.argv[2] not in zipfile.ZipFile(sys.argv[1]).namelist())' \
    "$wheel" "$need" || die "the wheel lacks $need"
done
cp "$STAGE"/dist/walkerd-"$version".tar.gz "$wheel" "$OUT/"
echo "$OUT/$(basename "$wheel")"
