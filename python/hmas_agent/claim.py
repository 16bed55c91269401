"""The claim of an agent's index: its declaration (docs/protocol.md, "The claim").

It exists because the claim must be made in one step, so that two processes can never both
hold an index: the whole declaration is written under a name of this process's own, then
hard-linked to `declared/agent-<index>.json`, which fails when someone was first; the loser
reads the winner's declaration and says who holds the index.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

from .errors import AlreadyClaimed
from .frames import PROTOCOL

__all__ = ["MAX_TEXT", "declaration", "claim", "declared_path"]

#: The most bytes (UTF-8) of a declaration's `name`, `version` and `language`.
MAX_TEXT = 64


def _text(field: str, value: str) -> str:
    """`value`, checked to be printable, not empty and at most [`MAX_TEXT`] bytes (hmas
    refuses an empty one too)."""
    value = str(value)
    if not value or not value.isprintable() or len(value.encode("utf-8")) > MAX_TEXT:
        raise ValueError(
            f"declaration {field} {value!r}: must be printable text of 1 to {MAX_TEXT} bytes"
        )
    return value


def declaration(
    run: str,
    index: int,
    *,
    name: str,
    version: str,
    language: str,
    scenario_sha256: str,
    pid: int | None = None,
) -> dict:
    """The declaration object of agent `index` (from 0) of `run`, of this process (or `pid`)."""
    return {
        "protocol": PROTOCOL,
        "run": run,
        "index": int(index),
        "pid": os.getpid() if pid is None else int(pid),
        "name": _text("name", name),
        "version": _text("version", version),
        "language": _text("language", language),
        "scenario_sha256": scenario_sha256,
    }


def declared_path(root: str | os.PathLike, index: int) -> Path:
    """`<root>/declared/agent-<index>.json`."""
    return Path(root) / "declared" / f"agent-{index}.json"


def claim(root: str | os.PathLike, run: str, index: int, decl: dict) -> Path:
    """Creates `declared/agent-<index>.json` in the run's directory `root` holding `decl`, in
    one step (written whole under `.agent-<index>.json.<pid>`, then `link(2)`); returns its
    path. Raises [`AlreadyClaimed`], naming the claimant, when the index is claimed already."""
    directory = Path(root) / "declared"
    try:
        directory.mkdir(mode=0o700)
    except FileExistsError:
        pass
    target = declared_path(root, index)
    temp = directory / f".agent-{index}.json.{os.getpid()}"
    data = (json.dumps(decl, separators=(",", ":")) + "\n").encode("utf-8")
    fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(temp, target)
        except OSError as e:
            if e.errno != errno.EEXIST:
                raise
            raise AlreadyClaimed(run, index + 1, _read(target)) from None
    finally:
        try:
            os.unlink(temp)
        except FileNotFoundError:
            pass
    return target


def _read(path: Path) -> dict | None:
    """The declaration in `path`, or None when it cannot be read as one."""
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else None
