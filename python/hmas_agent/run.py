"""Finding a run and reading what it says about itself (docs/protocol.md, "Finding the run").

It exists so that the checks an agent makes before it touches a run — is there such a run,
does it speak protocol version 1, is its link iceoryx2, does it wait for this agent — are made
in one place, each with an error that names what it found, before anything is claimed.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import NotExternal, ProtocolMismatch, RunNotFound, RunTimeout, UnsupportedLink
from .frames import PROTOCOL

__all__ = ["DEFAULT_BASE", "RunInfo", "read_info", "list_runs", "find_run", "root_of"]

#: Where runs live unless `hmas run --base` says otherwise.
DEFAULT_BASE = Path("/tmp/hmas")

#: How often the waits for a run's files look again, s.
POLL = 0.01


def root_of(run: str, base: str | os.PathLike = DEFAULT_BASE) -> Path:
    """The run's directory, `<base>/<id>/`."""
    return Path(base) / run


def read_info(path: str | os.PathLike) -> dict[str, str]:
    """The `key=value` lines of an `info` file (lines without `=` are ignored)."""
    text = Path(path).read_text(encoding="utf-8")
    pairs = (line.split("=", 1) for line in text.splitlines() if "=" in line)
    return {k.strip(): v.strip() for k, v in pairs}


def list_runs(base: str | os.PathLike = DEFAULT_BASE) -> list[str]:
    """The ids of the runs under `base` (the directories that hold an `info` file), sorted."""
    try:
        entries = sorted(Path(base).iterdir())
    except OSError:
        return []
    return [p.name for p in entries if (p / "info").is_file()]


@dataclass(frozen=True)
class RunInfo:
    """What a run's `info` says, parsed. `keys` holds every line as read (other keys
    included); the other fields are the keys an agent needs."""

    #: The run id, `<pid>-<hex>`.
    run: str
    #: The run's directory, `<base>/<id>/`.
    root: Path
    #: The protocol version the run speaks (None when `info` names none).
    protocol: int | None
    #: N, the number of agents.
    agents: int
    #: `lockstep` or `realtime`.
    mode: str
    #: The run's link (an external agent needs `iceoryx2`).
    link: str
    #: The indices (from 0) of the agents that wait for an external process.
    external: tuple[int, ...]
    #: The SHA-256 of the scenario text, 64 lower-case hex digits ("" when absent).
    scenario_sha256: str
    #: The horizon K: the last tick is K (None when absent).
    ticks: int | None
    #: Every `key=value` line of `info`.
    keys: dict[str, str] = field(repr=False)

    @property
    def realtime(self) -> bool:
        """Whether the run is paced by the clock (`mode=realtime`)."""
        return self.mode == "realtime"

    @classmethod
    def parse(cls, run: str, root: Path, keys: dict[str, str]) -> "RunInfo":
        """The fields of `keys` (an `info` file's lines); ValueError when one an agent needs
        is missing or malformed."""
        try:
            agents = int(keys["agents"])
            mode = keys["mode"]
        except (KeyError, ValueError) as e:
            raise ValueError(f"{root / 'info'}: no valid `agents` and `mode` ({e})") from None
        protocol = keys.get("protocol")
        external = tuple(int(i) for i in keys.get("external", "").split(",") if i.strip())
        ticks = keys.get("ticks")
        return cls(
            run=run,
            root=root,
            protocol=int(protocol) if protocol is not None and protocol.isdigit() else None,
            agents=agents,
            mode=mode,
            link=keys.get("link", "iceoryx2"),
            external=external,
            scenario_sha256=keys.get("scenario-sha256", "").lower(),
            ticks=int(ticks) if ticks is not None and ticks.isdigit() else None,
            keys=dict(keys),
        )

    def check(self, index: int) -> None:
        """Raises unless agent `index` (from 0) can join: the run speaks this package's
        protocol version ([`ProtocolMismatch`]), runs over iceoryx2 ([`UnsupportedLink`]),
        and waits for an external process as that agent ([`NotExternal`])."""
        if self.protocol != PROTOCOL:
            raise ProtocolMismatch(self.run, self.keys.get("protocol"), PROTOCOL)
        if self.link != "iceoryx2":
            raise UnsupportedLink(self.run, self.link)
        if index not in self.external or not 0 <= index < self.agents:
            raise NotExternal(self.run, index + 1, list(self.external), self.agents)


#: How long [`find_run`] waits for a run's directory that is not there, s.
ABSENT = 2.0


def find_run(
    run: str, base: str | os.PathLike = DEFAULT_BASE, timeout: float = 30.0
) -> RunInfo:
    """The run `run` under `base`, once its `info` and `model.json` are there: waits up to
    `timeout` s for them. Raises [`RunNotFound`] when the run's directory is not there within
    [`ABSENT`] s (`hmas run` makes it before it prints the id: a run that is not there is a
    mistyped id or a run that ended; the error names the runs there are), [`RunTimeout`] when
    it is but its files did not come."""
    if not run or "/" in run or run in (".", ".."):
        raise RunNotFound(root_of(str(run).replace("/", "_") or "''", base), list_runs(base), 0)
    root = root_of(run, base)
    start = time.monotonic()
    deadline = start + timeout
    problem = None
    while True:
        if not root.is_dir() and time.monotonic() - start >= min(ABSENT, timeout):
            raise RunNotFound(root, list_runs(base), min(ABSENT, timeout))
        if (root / "info").is_file() and (root / "model.json").is_file():
            try:
                return RunInfo.parse(run, root, read_info(root / "info"))
            except (OSError, ValueError) as e:  # being written, or unreadable
                problem = e
        if time.monotonic() >= deadline:
            break
        time.sleep(POLL)
    if not root.is_dir():
        raise RunNotFound(root, list_runs(base), timeout)
    missing = [n for n in ("info", "model.json") if not (root / n).is_file()]
    what = f"{' and '.join(missing)} missing" if missing else f"info unreadable: {problem}"
    raise RunTimeout(f"run {run} ({root}) is not ready within {timeout:g} s: {what}")
