"""Real processes for the Python checks: one in the background with its stdout and stderr
collected line by line (so a test can wait for a line while the process runs, and show all of
it when an assertion fails), and the messages of a recording's topic as dicts.
"""

from __future__ import annotations

import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from check_recording import REPO, to_dict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


class Proc:
    """`args` started in the background in the repository, stdin from /dev/null, its output
    collected; `name` says which process it is in failures."""

    def __init__(self, args: list, name: str) -> None:
        self.name = name
        self.args = [str(a) for a in args]
        self.proc = subprocess.Popen(self.args, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._changed = threading.Condition()
        streams = ((self.proc.stdout, self.stdout), (self.proc.stderr, self.stderr))
        self._threads = [threading.Thread(target=self._drain, args=s, daemon=True) for s in streams]
        for t in self._threads:
            t.start()

    def _drain(self, stream, lines: list[str]) -> None:
        for line in stream:
            with self._changed:
                lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def line(self, lines: list[str], pattern: re.Pattern, timeout: float) -> re.Match:
        """The first match of `pattern` in a line of `lines` (its `stdout` or `stderr`), waiting
        up to `timeout` s for it; fails the test if the process ends or the time passes first."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for text in lines:
                    if m := pattern.search(text):
                        return m
                if self.proc.poll() is not None and not any(t.is_alive() for t in self._threads):
                    pytest.fail(f"{self.name} exited {self.proc.returncode} before printing {pattern.pattern!r}\n{self.output()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    pytest.fail(f"{self.name} printed no {pattern.pattern!r} within {timeout} s\n{self.output()}")
                self._changed.wait(min(left, 0.5))

    def wait(self, timeout: float) -> int:
        """Its exit code, once it exited (fails the test after `timeout` s) and its output is in."""
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} still running after {timeout} s\n{self.output()}")
        for t in self._threads:
            t.join(timeout=10)
        return code

    def stop(self, grace: float = 10.0) -> None:
        """Ends it if it still runs (after a failure): SIGINT, then SIGKILL after `grace` s."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def err(self) -> str:
        return "".join(self.stderr)

    def output(self) -> str:
        return f"$ {' '.join(self.args)}\nstdout:\n{''.join(self.stdout)}\nstderr:\n{self.err()}"


def topic(path: Path, name: str) -> list[dict]:
    """The messages on `name`, decoded from the file's own schema (check_recording.to_dict)."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [to_dict(v) for _s, _c, _m, v in reader.iter_decoded_messages(topics=[name])]
