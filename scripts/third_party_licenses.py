#!/usr/bin/env python3
"""Writes the licences of everything compiled into the tiepoint program, for its packages.

    scripts/third_party_licenses.py TARGET_TRIPLE OUT.txt

The crates are those `cargo metadata` resolves for the target, reached from the `tiepoint`
package through normal dependencies (build-only and dev-only ones are not shipped). Each
crate's own licence files are copied (LICENSE*, COPYING*, NOTICE*, and licence texts beside
bundled fonts); a text several crates share is written once, after the list of its crates.
A crate that ships no licence text is listed with its SPDX expression.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

LICENCE_NAME = re.compile(r"^(licen[cs]e|copying|notice|copyright|unlicense|ofl|ufl)", re.I)


def licence_files(root: Path):
    """The licence texts a crate ships: at its root, and one folder down (fonts, vendored C)."""
    found = []
    for path in sorted(root.iterdir()):
        if path.is_file() and LICENCE_NAME.match(path.name):
            found.append(path)
        elif path.is_dir() and not path.name.startswith(".") and path.name not in ("src", "tests", "benches", "examples", "target"):
            for sub in sorted(path.iterdir()):
                beside_font = sub.suffix == ".txt" and any(
                    sub.with_suffix(s).exists() for s in (".ttf", ".otf")
                )
                if sub.is_file() and (LICENCE_NAME.match(sub.name) or beside_font):
                    found.append(sub)
    return found


def shipped(metadata):
    """Package ids reachable from tiepoint through normal dependencies."""
    nodes = {n["id"]: n for n in metadata["resolve"]["nodes"]}
    root = next(p["id"] for p in metadata["packages"] if p["name"] == "tiepoint" and p["source"] is None)
    seen, todo = set(), [root]
    while todo:
        pid = todo.pop()
        if pid in seen:
            continue
        seen.add(pid)
        for dep in nodes[pid]["deps"]:
            if any(k["kind"] is None for k in dep["dep_kinds"]):
                todo.append(dep["pkg"])
    seen.discard(root)
    return seen


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    target, out = sys.argv[1], Path(sys.argv[2])
    metadata = json.loads(
        subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--locked", "--filter-platform", target],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    )
    packages = {p["id"]: p for p in metadata["packages"]}
    ours = sorted(
        (packages[i] for i in shipped(metadata)), key=lambda p: (p["name"], p["version"])
    )
    texts = {}  # licence text -> crates that ship it
    without = []
    for p in ours:
        if p["source"] is None:
            continue  # the workspace's own crates: tiepoint's licence
        label = f'{p["name"]} {p["version"]} ({p.get("license") or "licence not declared"})'
        files = licence_files(Path(p["manifest_path"]).parent)
        if p.get("license_file"):
            extra = Path(p["manifest_path"]).parent / p["license_file"]
            if extra.is_file() and extra not in files:
                files.append(extra)
        if not files:
            without.append(label)
        for f in files:
            text = f.read_text(encoding="utf-8", errors="replace").strip()
            # The same text wrapped or indented differently is one text.
            key = " ".join(text.split())
            texts.setdefault(key, (text, []))[1].append(f"{label}, {f.name}")
    rule = "=" * 78
    parts = [
        "Third-party software in tiepoint",
        "",
        f"The tiepoint program for {target} is built from its own crates (MIT OR Apache-2.0,",
        "LICENSE-MIT and LICENSE-APACHE) and the crates below, whose licences follow. It also",
        "embeds the EGM96 geoid (NGA/NASA, public domain): the 15' grid PROJ ships as egm96_15.gtx.",
        "The sample site is simulated by tiepoint itself and under tiepoint's licence.",
        "",
        f"{len([p for p in ours if p['source'] is not None])} crates:",
        "",
    ]
    parts += [f'  {p["name"]} {p["version"]}  {p.get("license") or "?"}' for p in ours if p["source"] is not None]
    if without:
        parts += ["", "These ship no licence text; their declared licence (SPDX) is the one above:"]
        parts += [f"  {w}" for w in without]
    for text, users in sorted(texts.values(), key=lambda t: t[1][0]):
        parts += ["", rule, *users, rule, "", text]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text("\n".join(parts) + "\n", encoding="utf-8")
    tmp.replace(out)
    print(f"{out}: {len(ours)} crates, {len(texts)} distinct licence texts, {out.stat().st_size // 1024} KiB")


if __name__ == "__main__":
    main()
