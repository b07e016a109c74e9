#!/usr/bin/env bash
# Renders assets/icons/tiepoint.svg to the PNG sizes the desktop and the window use, and packs
# them into the Windows icon (PNG entries, as Windows Vista and later read them). The outputs
# are committed; run this after changing the SVG. Needs rsvg-convert (Debian: librsvg2-bin).
set -euo pipefail
cd "$(dirname "$0")/../assets/icons"
sizes=(16 32 48 64 128 256)
for s in "${sizes[@]}"; do
  rsvg-convert -w "$s" -h "$s" tiepoint.svg -o "tiepoint-$s.png"
done
python3 - "${sizes[@]}" <<'PY'
import struct, sys
sizes = [int(s) for s in sys.argv[1:]]
pngs = [open(f"tiepoint-{s}.png", "rb").read() for s in sizes]
head = struct.pack("<HHH", 0, 1, len(sizes))
offset = 6 + 16 * len(sizes)
for s, png in zip(sizes, pngs):
    # width and height 0 mean 256 in an ICO directory entry
    head += struct.pack("<BBBBHHII", s % 256, s % 256, 0, 0, 1, 32, len(png), offset)
    offset += len(png)
open("tiepoint.ico", "wb").write(head + b"".join(pngs))
PY
