"""Shared fixtures: the repository's sample site, the CLI built beside the package (the
reference every test compares with), and calibrations fitted by the CLI."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SITE = ROOT / "sample_data" / "site"
FIXTURES = ROOT / "tests" / "fixtures"


def cli_path() -> Path:
    """The `tiepoint` binary: $TIEPOINT_BIN, else the workspace's release build."""
    path = Path(os.environ.get("TIEPOINT_BIN", ROOT / "target" / "release" / "tiepoint"))
    if not path.is_file():
        pytest.fail(f"{path} is missing: build it with `cargo build --release` first")
    return path


def run_cli(*args, check=True) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(cli_path()), *map(str, args)], capture_output=True, text=True, check=check
    )


@pytest.fixture(scope="session")
def cli():
    return run_cli


@pytest.fixture(scope="session")
def calibrations(tmp_path_factory):
    """The sample site's NE and SW calibrations, fitted by `tiepoint fit -o`."""
    out = tmp_path_factory.mktemp("calibrations")
    made = {}
    for name in ("ne", "sw"):
        path = out / f"{name}.calib.json"
        run_cli("fit", "--pairs", ROOT / "sample_data" / f"{name}_pairs.csv", "-o", path)
        made[name] = path
    return made
