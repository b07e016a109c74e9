#!/usr/bin/env bash
# Builds tiepoint's packages from this source tree:
#
#   scripts/package.sh deb       target/debian/tiepoint_VERSION-1_ARCH.deb (cargo-deb)
#   scripts/package.sh windows   target/package/tiepoint-VERSION-windows-x86_64.zip
#   scripts/package.sh all       both
#
# deb needs cargo-deb (installed here at the version below when missing) and dpkg;
# windows needs the Rust target x86_64-pc-windows-gnu and MinGW-w64 (Debian:
# gcc-mingw-w64-x86-64 g++-mingw-w64-x86-64). Both carry the sample site, the licences and
# THIRD-PARTY-LICENSES.txt (scripts/third_party_licenses.py).
set -euo pipefail
cd "$(dirname "$0")/.."

CARGO_DEB_VERSION=3.8.0
WINDOWS_TARGET=x86_64-pc-windows-gnu
version=$(cargo metadata --format-version 1 --no-deps --locked |
  python3 -c 'import json,sys; print(next(p["version"] for p in json.load(sys.stdin)["packages"] if p["name"] == "tiepoint"))')
out=target/package
mkdir -p "$out"

# The sample site as shipped, copied to target/package/sample_data/site: its tracked files
# only (not the exports or autosaves a session or a test left), or all of it outside git.
stage_site() {
  rm -rf "$out/sample_data"
  mkdir -p "$out/sample_data/site"
  if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    git ls-files -z sample_data/site | xargs -0 cp --parents -t "$out"
  else
    cp -r sample_data/site/. "$out/sample_data/site/"
  fi
  if [ ! -f "$out/sample_data/site/project.json" ]; then
    echo "package: sample_data/site has no project.json: run tiepoint simulate --out sample_data/site" >&2
    exit 1
  fi
}

deb() {
  # dpkg-shlibdeps ($auto in the Depends) comes with dpkg-dev; without it cargo-deb only warns.
  command -v dpkg-shlibdeps >/dev/null ||
    { echo "package: dpkg-shlibdeps is missing (Debian: apt-get install dpkg-dev)" >&2; exit 1; }
  stage_site
  if ! cargo deb --version 2>/dev/null | grep -q "$CARGO_DEB_VERSION"; then
    cargo install cargo-deb --version "$CARGO_DEB_VERSION" --locked
  fi
  python3 scripts/third_party_licenses.py x86_64-unknown-linux-gnu "$out/THIRD-PARTY-LICENSES.txt"
  if command -v desktop-file-validate >/dev/null; then
    desktop-file-validate assets/tiepoint.desktop
  fi
  # The release build, stripped in the package (the build keeps its line tables).
  cargo build --release --locked --bin tiepoint
  cargo deb --no-build --locked --strip
  local deb
  deb=$(ls -t target/debian/tiepoint_"$version"-*.deb | head -n 1)
  echo "package: $deb ($(du -h "$deb" | cut -f1))"
  dpkg-deb --info "$deb" | grep -E '^ (Package|Version|Depends|Installed-Size):'
  dpkg-deb --field "$deb" Depends | grep -q 'libc6 (>=' ||
    { echo "package: $deb does not depend on a libc6 version: dpkg-shlibdeps found nothing" >&2; exit 1; }
}

windows() {
  stage_site
  python3 scripts/third_party_licenses.py "$WINDOWS_TARGET" "$out/THIRD-PARTY-LICENSES-windows.txt"
  # Stripped, without line tables: this build is for the zip only (its own target folder).
  CARGO_PROFILE_RELEASE_DEBUG=false CARGO_PROFILE_RELEASE_STRIP=symbols \
    cargo build --release --locked --target "$WINDOWS_TARGET" --bin tiepoint
  local exe=target/$WINDOWS_TARGET/release/tiepoint.exe
  # Windows has none of MinGW's run-time DLLs: the program must import system DLLs only.
  local dlls
  dlls=$(x86_64-w64-mingw32-objdump -p "$exe" | sed -n 's/^\s*DLL Name: //p' | sort -u)
  if echo "$dlls" | grep -qiE '^lib|mingw|pthread'; then
    echo "package: $exe needs MinGW's DLLs, which Windows does not have:" >&2
    echo "$dlls" >&2
    exit 1
  fi
  if ! x86_64-w64-mingw32-objdump -h "$exe" | grep -q '\.rsrc'; then
    echo "package: $exe has no resources: build.rs did not link its icon" >&2
    exit 1
  fi
  local name="tiepoint-$version-windows-x86_64"
  local zip="$out/$name.zip"
  python3 - "$zip" "$name" "$exe" <<'PY'
import os, sys, zipfile
zip_path, name, exe = sys.argv[1:4]
files = [
    (exe, "tiepoint.exe"),
    ("assets/windows/README.txt", "README.txt"),
    ("LICENSE-MIT", "LICENSE-MIT.txt"),
    ("LICENSE-APACHE", "LICENSE-APACHE.txt"),
    ("target/package/THIRD-PARTY-LICENSES-windows.txt", "THIRD-PARTY-LICENSES.txt"),
]
site = "target/package/sample_data/site"
for root, _, names in sorted(os.walk(site)):
    for n in sorted(names):
        src = os.path.join(root, n)
        files.append((src, "sample_data/site/" + os.path.relpath(src, site).replace(os.sep, "/")))
tmp = zip_path + ".tmp"
with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
    for src, dest in files:
        data = open(src, "rb").read()
        if dest.endswith(".txt"):
            # Notepad before Windows 10 (1809) shows LF-only text on one line.
            data = data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")
        info = zipfile.ZipInfo(f"{name}/{dest}", date_time=(2026, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o644 << 16
        z.writestr(info, data)
os.replace(tmp, zip_path)
print(f"package: {zip_path} ({os.path.getsize(zip_path) / 2**20:.1f} MiB, {len(files)} files;"
      f" tiepoint.exe {os.path.getsize(exe) / 2**20:.1f} MiB)")
PY
}

case "${1:-}" in
  deb) deb ;;
  windows) windows ;;
  all) deb; windows ;;
  *) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
