"""What can go wrong when an agent joins a run, as exceptions that say it plainly.

It exists so that a user's script can tell a typo in the run id from a run of another
protocol version or an index someone else holds, and so that every message names what it is
about: the directory, both versions, the agent number (from 1, as on the command line), the
run, the tick.
"""

from __future__ import annotations

__all__ = [
    "AgentError",
    "RunNotFound",
    "RunTimeout",
    "ProtocolMismatch",
    "UnsupportedLink",
    "NotExternal",
    "AlreadyClaimed",
    "Refused",
    "RunGone",
    "OtherScenario",
    "BadControl",
]


class AgentError(Exception):
    """The base of every error of this package."""


class RunNotFound(AgentError):
    """There is no run directory `<base>/<id>/` (within the timeout). `directory` is the
    path looked for, `runs` the ids of the runs that exist under the base directory."""

    def __init__(self, directory, runs: list[str], waited: float) -> None:
        self.directory = directory
        self.runs = list(runs)
        self.waited = waited
        there = (
            f"the runs under {directory.parent} are: {', '.join(self.runs)}"
            if self.runs
            else f"there is no run under {directory.parent}"
        )
        super().__init__(
            f"no such run: {directory} does not exist (waited {waited:g} s); {there}"
        )


class RunTimeout(AgentError, TimeoutError):
    """The run did not get as far as the agent needs within the timeout (its `info`, its
    services, its first state)."""


class ProtocolMismatch(AgentError):
    """The run speaks another protocol version than this package (`theirs` is None when the
    run's `info` names none: an hmas from before the protocol)."""

    def __init__(self, run: str, theirs: str | None, ours: int) -> None:
        self.run, self.theirs, self.ours = run, theirs, ours
        said = f"protocol version {theirs}" if theirs is not None else "no protocol version"
        super().__init__(
            f"run {run} speaks {said}, this agent (hmas_agent) speaks protocol version {ours}"
        )


class UnsupportedLink(AgentError):
    """The run's link is not iceoryx2, the only link an external agent can join."""

    def __init__(self, run: str, link: str) -> None:
        self.run, self.link = run, link
        super().__init__(
            f"run {run} runs over the link {link!r}; an external agent joins only a run over "
            "iceoryx2 (hmas run --link iceoryx2, the default)"
        )


class NotExternal(AgentError):
    """The agent is not one the run waits for (`external` in `info`, indices from 0)."""

    def __init__(self, run: str, agent: int, external: list[int], agents: int) -> None:
        self.run, self.agent, self.external, self.agents = run, agent, list(external), agents
        if not 1 <= agent <= agents:
            why = f"the run has {agents} agents (1 to {agents})"
        elif self.external:
            why = "the run waits for " + ", ".join(f"agent {i + 1}" for i in self.external)
        else:
            why = "the run waits for no external agent"
        super().__init__(
            f"agent {agent} of run {run} is not external: {why} "
            f"(start the run with `hmas run SCENARIO --external agent:{agent}`)"
        )


class AlreadyClaimed(AgentError):
    """Another process declared itself as this agent first (`claimant` is its declaration,
    or None when it could not be read)."""

    def __init__(self, run: str, agent: int, claimant: dict | None) -> None:
        self.run, self.agent, self.claimant = run, agent, claimant
        if claimant is None:
            who = "another process (its declaration could not be read)"
        else:
            who = (
                f"pid {claimant.get('pid')} ({claimant.get('name')!s} "
                f"{claimant.get('version')!s}, {claimant.get('language')!s})"
            )
        super().__init__(f"agent {agent} of run {run} is claimed already by {who}")


class Refused(AgentError):
    """hmas refused this agent's declaration; `reason` is the text of
    `refused/agent-<index>`."""

    def __init__(self, run: str, agent: int, reason: str) -> None:
        self.run, self.agent, self.reason = run, agent, reason
        super().__init__(f"run {run} refused agent {agent}: {reason}")


class RunGone(AgentError):
    """The run's directory was removed before the agent had its first state: `hmas run`
    stopped the run (its output says why: a refusal whose file went with the directory, an
    agent that did not attach in time, a signal)."""

    def __init__(self, run: str, agent: int, directory) -> None:
        self.run, self.agent, self.directory = run, agent, directory
        super().__init__(
            f"run {run} ended before agent {agent} had its first state: {directory} is gone "
            "(hmas run stopped the run; its output says why)"
        )


class OtherScenario(AgentError):
    """A state carries another scenario's hash than the run's `info` says."""

    def __init__(self, run: str, agent: int, tick: int, theirs: str, ours: str) -> None:
        self.run, self.agent, self.tick = run, agent, tick
        super().__init__(
            f"agent {agent} of run {run}: State({tick}) is of another scenario "
            f"(sha256 {theirs}) than the run's info says (sha256 {ours})"
        )


class BadControl(AgentError, ValueError):
    """A law answered with something that is no control: the wrong shape, or a number that
    is not finite (the plant would refuse it)."""
