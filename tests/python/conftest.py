"""Fixtures shared by the Python checks: the real schemas, read from a short `hmas sim` run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from check_recording import REPO  # noqa: E402

# The binary scripts/test builds (cargo build --workspace --bins), or $HMAS_BIN.
_TARGET = Path(os.environ.get("CARGO_TARGET_DIR", "target"))
BIN = Path(os.environ.get("HMAS_BIN") or (REPO / _TARGET / "debug" / "hmas"))


@pytest.fixture(scope="session")
def schema_recording(tmp_path_factory) -> Path:
    """A recording of 50 ticks of paper-fig3 made by the real `hmas sim`, once per session:
    where the synthetic recordings take their FileDescriptorSets from."""
    if not BIN.is_file():
        pytest.fail(f"{BIN} is missing: build it first (cargo build --workspace --bins)")
    tmp = tmp_path_factory.mktemp("schemas")
    text = (REPO / "scenarios" / "paper-fig3.toml").read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^duration\s*=.*$", "duration = 0.05", text, count=1)
    assert n == 1, "paper-fig3.toml has no top-level `duration = …` line"
    scenario = tmp / "short-fig3.toml"
    scenario.write_text(text, encoding="utf-8")
    out = tmp / "short.mcap"
    proc = subprocess.run(
        [str(BIN), "sim", str(scenario), "--out", str(out)],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, f"hmas sim exited {proc.returncode}:\n{proc.stderr}"
    return out


@pytest.fixture(scope="session")
def schemas(schema_recording) -> dict[str, bytes]:
    """Message name -> FileDescriptorSet, as the binary writes them."""
    from synthetic import schemas_from

    return schemas_from(schema_recording)
