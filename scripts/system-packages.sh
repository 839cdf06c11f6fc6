#!/bin/sh
# The Debian packages the project needs beside Python, installed in one place for `make` and CI:
#   gcc       compiles the FMUs' C shim and the C test host;
#   libtbb12  runtime library of the ecos CLI and ecospy (the Ecos interop tests).
# As root (or with password-less sudo) on a machine with apt-get, missing packages are installed;
# otherwise each missing one is named with the command that installs it, and the tests that need
# it fail saying so. Exit status 0 in every case: a missing package costs only its own tests.
set -u

missing=""
command -v gcc >/dev/null 2>&1 || missing="$missing gcc"
if ! { dpkg -s libtbb12 >/dev/null 2>&1 || ldconfig -p 2>/dev/null | grep -q 'libtbb\.so\.12'; }; then
  missing="$missing libtbb12"
fi
[ -z "$missing" ] && exit 0

if command -v apt-get >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    sudo=""
  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    sudo="sudo -n"
  else
    sudo="none"
  fi
  if [ "$sudo" != none ]; then
    echo "installing Debian packages:$missing"
    # shellcheck disable=SC2086
    $sudo apt-get update -qq >/dev/null 2>&1 || true
    # shellcheck disable=SC2086
    log=$(mktemp)
    # shellcheck disable=SC2086
    if DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq $missing >"$log" 2>&1; then
      rm -f "$log"
      exit 0
    fi
    cat "$log" >&2
    rm -f "$log"
  fi
fi
echo "warning: missing system packages:$missing; install them with: sudo apt-get install$missing" >&2
echo "         (gcc: the FMUs' C shim and C host tests; libtbb12: the Ecos interop tests)" >&2
exit 0
