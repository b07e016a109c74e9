#!/usr/bin/env bash
# The app's memory and CPU in a real window while the cursor moves over the 3-D view for
# 40 s, the capture paused (issue 24, item 10): each move repaints the window.
# Needs xvfb, xauth, xdotool, mesa-vulkan-drivers. Run from the source folder.
# Usage: scripts/real_window_hover_memory.sh [BINARY]
set -u
bin=${1:-target/release/tiepoint}
export XDG_RUNTIME_DIR=$(mktemp -d); chmod 700 $XDG_RUNTIME_DIR
xvfb-run -a -s "-screen 0 1600x1000x24" bash -c '
  "$1" >/tmp/real_window_hover_memory.log 2>&1 & pid=$!
  sleep 12
  r0=$(( $(awk "/VmRSS/ {print \$2}" /proc/$pid/status)/1024 )); c0=$(awk "{print \$14+\$15}" /proc/$pid/stat)
  end=$((SECONDS+40))
  while [ $SECONDS -lt $end ]; do for x in 600 640 680 720 680 640; do xdotool mousemove $x 500; sleep 0.05; done; done
  r1=$(( $(awk "/VmRSS/ {print \$2}" /proc/$pid/status)/1024 )); c1=$(awk "{print \$14+\$15}" /proc/$pid/stat)
  echo "rss $r0 -> $r1 MB, cpu $(( (c1-c0) ))/100 s in 40 s"
  kill $pid' _ "$bin"
