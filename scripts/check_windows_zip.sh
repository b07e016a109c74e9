#!/usr/bin/env bash
# Runs the Windows zip's tiepoint.exe under Wine as a user of the zip would: unpacked in a
# folder of its own, the commands on the sample site beside it. Its outputs must be the
# Linux build's, byte for byte. The window is not tried (wgpu finds no device under Wine).
#
#   scripts/check_windows_zip.sh     after scripts/package.sh windows and a Linux release build
#
# Needs wine64 (Debian: wine64) and MinGW-w64. Debian's Wine 8 lacks bcryptprimitives.dll,
# whose ProcessPrng Rust's standard library imports (Windows 10 and later have it), so a
# stand-in for that one function is built here, put beside the program for this check only,
# and never shipped: it fills the buffer from Wine's RtlGenRandom.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
zip=$(ls -t target/package/tiepoint-*-windows-x86_64.zip | head -n 1)
linux="$repo/target/release/tiepoint"
wine=$(command -v wine64 || echo /usr/lib/wine/wine64)
wineserver=$(command -v wineserver || echo /usr/lib/wine/wineserver64)
work=$(mktemp -d)
# Wine's server outlives the program: it is stopped before its prefix goes.
trap 'WINEPREFIX="$work/wineprefix" "$wineserver" -k 2>/dev/null || true; rm -rf "$work"' EXIT

python3 -c 'import sys, zipfile; zipfile.ZipFile(sys.argv[1]).extractall(sys.argv[2])' "$zip" "$work"
dir=$(ls -d "$work"/tiepoint-*-windows-x86_64)
cat > "$work/bcryptprimitives.c" <<'C'
#include <windows.h>
BOOLEAN WINAPI SystemFunction036(PVOID buffer, ULONG length); /* RtlGenRandom */
__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T len) {
    while (len) {
        ULONG n = len > 0x10000000 ? 0x10000000 : (ULONG)len;
        if (!SystemFunction036(data, n)) return FALSE;
        data += n;
        len -= n;
    }
    return TRUE;
}
C
x86_64-w64-mingw32-gcc -shared -O2 -o "$dir/bcryptprimitives.dll" "$work/bcryptprimitives.c" -ladvapi32

export WINEDEBUG=-all WINEPREFIX="$work/wineprefix"
win() { (cd "$dir" && timeout 300 "$wine" ./tiepoint.exe "$@" | tr -d '\r'); }
lin() { (cd "$dir" && "$linux" "$@"); }
fail() { echo "check_windows_zip: $*" >&2; exit 1; }

version=$(win --version)
echo "check_windows_zip: $version runs under $("$wine" --version)"
[ "$version" = "$(lin --version)" ] || fail "--version says $version"

# The sample site is found beside the program.
site=$(win sample-site)
case "$site" in
  '\\?\'*) fail "sample-site says $site: a path with the \\?\ prefix users should not see" ;;
esac
case "$site" in
  *'\tiepoint-'*'-windows-x86_64\sample_data\site') ;;
  *) fail "sample-site found $site, not the folder beside tiepoint.exe" ;;
esac

# The same numbers as the Linux build: a fit, an export, a capture read and mapped.
win fit --pairs 'sample_data\site\ne_survey_pairs.csv' -o win.json > "$work/win_fit.txt"
lin fit --pairs 'sample_data/site/ne_survey_pairs.csv' -o lin.json > "$work/lin_fit.txt"
cmp "$dir/win.json" "$dir/lin.json" || fail "the calibration documents differ"
sed -i 's#\\#/#g; s#win.json#OUT#' "$work/win_fit.txt"
sed -i 's#lin.json#OUT#' "$work/lin_fit.txt"
diff "$work/win_fit.txt" "$work/lin_fit.txt" || fail "the fit tables differ"
win export --calib win.json --format pdal -o win_pdal.json
lin export --calib lin.json --format pdal -o lin_pdal.json
cmp "$dir/win_pdal.json" "$dir/lin_pdal.json" || fail "the PDAL pipelines differ"
win info --json 'sample_data\site\ne.pcap' | sed 's#\\\\#/#g' > "$work/win_info.json"
lin info --json 'sample_data/site/ne.pcap' > "$work/lin_info.json"
diff "$work/win_info.json" "$work/lin_info.json" || fail "info --json differs"
win apply --calib win.json --frames 3..5 -o win_points.csv 'sample_data\site\ne.pcap' > /dev/null
lin apply --calib lin.json --frames 3..5 -o lin_points.csv 'sample_data/site/ne.pcap' > /dev/null
cmp "$dir/win_points.csv" "$dir/lin_points.csv" || fail "the mapped points differ"
echo "check_windows_zip: tiepoint.exe under Wine found its sample site and wrote the Linux build's" \
  "fit, PDAL export, capture summary and $(($(wc -l < "$dir/win_points.csv") - 1)) mapped points byte for byte"
