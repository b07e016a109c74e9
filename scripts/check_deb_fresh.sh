#!/usr/bin/env bash
# Installs the .deb on a fresh, minimal Debian 12 (debootstrap --variant=minbase in a
# chroot, no Recommends), as on a field laptop that never saw a Rust toolchain, and tries it
# there: its Depends alone must bring what the program loads at run time. The sample site is
# found in /usr/share, its pairs fit, and the window opens on it under Xvfb (the one thing
# added for the check: a display).
#
#   scripts/check_deb_fresh.sh [target/debian/tiepoint_*.deb]
#
# Needs root (or sudo), debootstrap and the Debian mirror (deb.debian.org).
set -euo pipefail
cd "$(dirname "$0")/.."
deb=${1:-$(ls -t target/debian/tiepoint_*.deb | head -n 1)}
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
root=$(mktemp -d)
cleanup() {
  $SUDO umount "$root/proc" 2>/dev/null || true
  $SUDO rm -rf "$root"
}
trap cleanup EXIT

$SUDO debootstrap --variant=minbase bookworm "$root" http://deb.debian.org/debian >/dev/null
$SUDO mount -t proc proc "$root/proc"
$SUDO cp "$deb" "$root/tmp/tiepoint.deb"
$SUDO chroot "$root" /bin/bash -euo pipefail -c '
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends /tmp/tiepoint.deb >/dev/null
  echo "check_deb_fresh: installed with $(dpkg -l | grep -c "^ii") packages in all"
  cd /tmp
  site=$(tiepoint sample-site)
  test "$site" = /usr/share/tiepoint/sample_data/site
  tiepoint fit --pairs "$site/ne_survey_pairs.csv" -o /tmp/calib.json >/dev/null
  apt-get install -y -qq --no-install-recommends xvfb xauth x11-utils >/dev/null
  export XDG_RUNTIME_DIR=$(mktemp -d)
  chmod 700 "$XDG_RUNTIME_DIR"
  title=$(xvfb-run -a -s "-screen 0 1280x800x24" sh -c "
    tiepoint > /tmp/app.log 2>&1 & pid=\$!
    sleep 10
    kill -0 \$pid && xwininfo -root -tree | grep -o \"\\\"tiepoint — [^\\\"]*\\\"\" | head -n 1
    kill \$pid")
  case "$title" in
    *"Sample site"*"(not saved)"*) echo "check_deb_fresh: the window opened: $title" ;;
    *) echo "check_deb_fresh: the window did not open on the sample site ($title):"; cat /tmp/app.log; exit 1 ;;
  esac
'
