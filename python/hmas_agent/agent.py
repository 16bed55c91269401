"""An external agent: joins a run in agent I's place and answers its states
(docs/protocol.md, "Joining", "Every tick", "The end of a run").

It exists so that a law is one function of a [`State`]: [`Agent`] does the rest of the
protocol — the checks of `info`, the claim, the beats, the iceoryx2 ports, the `ready` and
`attached` barriers, the newest state in real time, the frames, the end — the same way for
every law, and says plainly why it could not.
"""

from __future__ import annotations

import ctypes
import math
import os
import platform
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from . import __version__
from .beats import Beater
from .claim import claim, declaration
from .errors import AgentError, BadControl, OtherScenario, Refused, RunGone, RunTimeout
from .frames import (
    PHASE_COMPUTING,
    PHASE_WAITING,
    STATUS_CUT_OFF,
    STATUS_RUNNING,
    AgentState,
    ControlFrame,
    StateHeader,
)
from .model import Model, load_model
from .run import DEFAULT_BASE, RunInfo, find_run

__all__ = ["Agent", "State", "Control", "Outcome", "ControlLike"]

#: How often a wait looks for the run's directory, ns.
_CHECK_NS = 20_000_000
#: How often, before the first state, a wait looks for a refusal and the run's directory, ns:
#: often, since `hmas run` removes the directory (and the refusal in it) soon after it stops
#: the run.
_FIRST_CHECK_NS = 1_000_000
#: How long a wait for a state polls with `sched_yield` between looks before it sleeps in
#: slices of [`_SLICE_US`], ns: in lockstep every process of the run polls so (the plant
#: wakes no sleeper when its own strategy is `yield`); in real time the plant wakes the
#: sleepers on `state.ready`, and a state comes every period, so the agent sleeps soon.
_SPIN_NS = {"lockstep": 5_000_000, "realtime": 200_000}
#: How long an agent that answered the horizon waits for the plant's final frame, s.
_FINAL = 1.0
#: The longest sleep of a wait, µs (a notification on `state.ready` ends it sooner).
_SLICE_US = 1000
#: The wire layout of a `hmas_Control`, for one `struct.pack_into` per tick.
_CONTROL = struct.Struct("<QII3d3d3dd QQ".replace(" ", ""))
assert _CONTROL.size == ctypes.sizeof(ControlFrame)


@dataclass
class Control:
    """What a law answers for one tick: the three terms the plant adds,
    `coupling + u + c_i·w`, and `phi_min`, the least φ_ij of the tick (+inf without
    partners or without φ). Vectors have 3 components or the scenario's dimension; unused
    components are 0."""

    coupling: Any = (0.0, 0.0, 0.0)
    u: Any = (0.0, 0.0, 0.0)
    w: Any = (0.0, 0.0, 0.0)
    phi_min: float = math.inf


#: What a law may return: an array-like u (3 or dim components: the whole command, coupling
#: and w sent as zeros, phi_min +inf), a [`Control`] (or any object with `coupling`, `u`,
#: `w`, `phi_min`), or a tuple `(coupling, u, w, phi_min)`.
ControlLike = Any


class State:
    """State(k) as the plant published it, read in place from shared memory.

    `positions` is a read-only numpy (N, 3) float64 **view** of the sample: no copy is made,
    and it is valid only while the state is being answered — during the `control(state)`
    call of [`Agent.run`], or until the next step of `for state in agent`. Copy it
    (`state.positions.copy()`) to keep it: afterwards the memory belongs to the run again and
    holds other ticks' positions. The third component is 0 in dimension 2."""

    __slots__ = (
        "tick",
        "t",
        "formation",
        "coupling",
        "status",
        "missed",
        "rejected",
        "loop_ns",
        "published_ns",
        "woke_ns",
        "positions",
        "index",
    )

    def __init__(self, header: StateHeader, positions: np.ndarray, woke_ns: int, index: int):
        #: k, the tick.
        self.tick = int(header.tick)
        #: t_k = k·dt, the simulated time, s.
        self.t = float(header.t)
        #: The formation in force (an index into `Model.formations`).
        self.formation = int(header.formation)
        #: The coupling matrix in force (an index into `Model.couplings.matrices`).
        self.coupling = int(header.coupling)
        #: 0 while the run goes on (only such states reach a law).
        self.status = int(header.status)
        #: Controls the plant replaced (missed) and refused (rejected) so far.
        self.missed = int(header.missed)
        self.rejected = int(header.rejected)
        #: The loop time of tick k − 1 and when the plant published this state (ns,
        #: CLOCK_MONOTONIC).
        self.loop_ns = int(header.loop_ns)
        self.published_ns = int(header.published_ns)
        #: When this agent had the state in hand (ns, CLOCK_MONOTONIC).
        self.woke_ns = woke_ns
        #: The N positions, a read-only view of shared memory (see the class's note).
        self.positions = positions
        #: This agent's index (from 0): `positions[index]` is its own position.
        self.index = index

    @property
    def x(self) -> np.ndarray:
        """This agent's own position, `positions[index]` (a view, as `positions`)."""
        return self.positions[self.index]

    def __repr__(self) -> str:
        return f"State(tick={self.tick}, t={self.t}, formation={self.formation}, coupling={self.coupling})"


@dataclass(frozen=True)
class Outcome:
    """How the run ended for the agent: `reason` is `horizon` (it answered State(K)),
    `over` (a state of status 1), `cut-off` (a state of status 2), `gone` (the run's
    directory was removed) or `closed` (the agent was closed, or its law raised, before the
    run's end); `tick` is the last tick answered (None before the first), `answered` how
    many states were answered."""

    reason: str
    tick: int | None
    answered: int

    @property
    def completed(self) -> bool:
        """Whether the run came to its end (the horizon or status 1), not cut off or gone."""
        return self.reason in ("horizon", "over")


@dataclass
class _Ports:
    """The iceoryx2 node and ports of the agent."""

    node: Any = None
    subscriber: Any = None
    listener: Any = None
    publisher: Any = None
    control_ready: Any = None
    hello: Any = None
    services: list = field(default_factory=list)

    def release(self, gone: bool) -> None:
        """Deletes the ports and drops the node. `gone`: the run's directory is removed
        already, so iceoryx2 finds none of its files; it would say so once per port, which
        is no news then, and is made quiet for it."""
        if gone and self.node is not None:
            import iceoryx2 as iox2

            iox2.set_log_level(iox2.LogLevel.Fatal)
        for port in (self.subscriber, self.listener, self.publisher, self.control_ready, self.hello):
            if port is not None:
                try:
                    port.delete()
                except Exception:  # the run's directory may be gone already
                    pass
        self.subscriber = self.listener = self.publisher = self.control_ready = self.hello = None
        self.services.clear()
        # The node has no delete(): dropping the last reference ends it.
        self.node = None
        if gone:
            import gc

            import iceoryx2 as iox2

            gc.collect()  # the node's end, before the log level is what it was
            iox2.set_log_level_from_env_or_default()


def _default_name() -> str:
    """The script's file name (`saturated.py`), else `hmas_agent`."""
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] not in ("", "-c", "-m") else ""
    return name[:64] or "hmas_agent"


class Agent:
    """Agent `agent` (from 1, as on `hmas run --external agent:I`) of the run `run`.

    The constructor finds the run under `base` (its files waited for up to `timeout` s), checks
    that it speaks protocol version 1, runs over iceoryx2 and waits for this agent, and reads
    its model ([`Agent.model`]); it claims nothing yet. [`Agent.run`] (or iterating) joins —
    declares the agent as `name`, `version`, `language` (defaults: the script's file name,
    this package's version, `python X.Y.Z`), beats, opens the ports, waits up to `timeout` s
    for State(0) — answers every state, and releases everything at the end.

    Use it as a context manager, or call [`Agent.close`], when it may be left before its
    end."""

    def __init__(
        self,
        run: str,
        agent: int,
        *,
        base: str | os.PathLike = DEFAULT_BASE,
        name: str | None = None,
        version: str | None = None,
        language: str | None = None,
        timeout: float = 30.0,
    ) -> None:
        if isinstance(agent, bool) or not isinstance(agent, int) or agent < 1:
            raise ValueError(f"agent {agent!r}: agents are numbered from 1, as on the command line")
        #: The agent's number, from 1.
        self.agent = agent
        #: Its index, from 0 (its slot in the state, the `agent` of its controls).
        self.index = agent - 1
        #: The process name, `agent-<index>`.
        self.process_name = f"agent-{self.index}"
        self.timeout = float(timeout)
        #: The run's `info`, parsed.
        self.info: RunInfo = find_run(run, base, timeout)
        self.info.check(self.index)
        self.run_id = run
        self.root = self.info.root
        #: The scenario as the run holds it (model.json).
        self.model: Model = load_model(self.root / "model.json")
        if self.model.agents != self.info.agents:
            raise AgentError(
                f"run {run}: model.json has {self.model.agents} agents, info says {self.info.agents}"
            )
        self.name = _default_name() if name is None else name
        self.version = __version__ if version is None else version
        self.language = f"python {platform.python_version()}" if language is None else language
        # The run's `info` file, as it is now: the run is gone once the path no longer names
        # this file (the directory alone says nothing: iceoryx2 makes its root path anew
        # when a port of this process is opened after the run removed it).
        st = os.stat(self.root / "info")
        self._info_id = (st.st_dev, st.st_ino)
        self._sha = self.info.scenario_sha256 or self.model.scenario_sha256
        self._hash = bytes.fromhex(self._sha)
        self._ticks = self.info.ticks if self.info.ticks is not None else self.model.ticks
        self._spin = _SPIN_NS.get(self.info.mode, _SPIN_NS["lockstep"])
        self._ports = _Ports()
        self._beater: Beater | None = None
        self._joined = False
        self._closed = False
        self._attached = False
        self._answered = 0
        self._last_tick: int | None = None
        self._current: State | None = None
        self._sent: int | None = None
        self._outcome: Outcome | None = None

    # ---- what a user calls -------------------------------------------------------------

    @property
    def outcome(self) -> Outcome | None:
        """How the run ended for this agent (None while it goes on)."""
        return self._outcome

    def run(self, control: Callable[[State], ControlLike]) -> Outcome:
        """Joins, then answers every state with `control(state)` until the run's end;
        releases everything and returns how it ended. `control` returns a [`ControlLike`];
        `state.positions` is valid only during the call."""
        states = iter(self)
        try:
            for state in states:
                self.send(control(state))
        finally:
            states.close()  # now, not when the traceback lets go of the generator
        assert self._outcome is not None
        return self._outcome

    def __iter__(self) -> Iterator[State]:
        """Joins, then yields every state to answer; answer each with [`Agent.send`] before
        the next step (in lockstep the run waits for it). Ends, releasing everything, at the
        run's end; [`Agent.outcome`] says how."""
        self.join()
        try:
            while True:
                sample = self._next_sample()
                if sample is None:
                    return
                try:
                    woke = time.monotonic_ns()
                    state = self._state_of(sample, woke)
                    if state is None:
                        return
                    self._current, self._sent = state, None
                    yield state
                    if self._sent != state.tick and not self.info.realtime:
                        raise AgentError(
                            f"agent {self.agent} of run {self.run_id}: no control sent for "
                            f"State({state.tick}) (call agent.send in the loop's body); in "
                            "lockstep the run waits for it"
                        )
                finally:
                    self._current = None
                    sample.delete()
                if self._ticks is not None and state.tick >= self._ticks:
                    self._end("horizon")
                    self._await_final()
                    return
        finally:
            self.close()

    def send(self, control: ControlLike) -> None:
        """Answers the state being answered (inside `for state in agent`) with `control`."""
        state = self._current
        if state is None:
            raise AgentError("agent.send: no state is being answered (call it inside `for state in agent`)")
        if self._sent == state.tick:
            raise AgentError(f"agent.send: State({state.tick}) is answered already")
        c = self._check(self._control_of(control), state.tick)
        self._publish(self._frame(state, c))
        self._sent = state.tick

    def join(self) -> None:
        """Claims the agent, starts beating, opens the ports and says they are up (the
        `ready` file and `hello`). [`Agent.run`] and iterating call it; call it yourself to
        join earlier."""
        if self._joined:
            return
        if self._closed:
            raise AgentError(f"agent {self.agent} of run {self.run_id}: closed")
        deadline = time.monotonic_ns() + int(self.timeout * 1e9)
        try:
            claim(self.root, self.run_id, self.index, self._declaration())
        except OSError as e:
            if self._gone():
                raise RunGone(self.run_id, self.agent, self.root) from e
            raise AgentError(f"agent {self.agent} of run {self.run_id}: cannot claim it: {e}") from e
        self._joined = True
        self._beater = Beater(self.root, self.process_name)
        self._beater.beat(PHASE_WAITING, force=True)
        try:
            self._open(deadline)
            self._say("ready")
        except AgentError:
            self.close()
            raise
        except Exception as e:
            self.close()
            if self._gone():
                raise RunGone(self.run_id, self.agent, self.root) from e
            raise AgentError(f"agent {self.agent} of run {self.run_id}: cannot join: {e}") from e
        except BaseException:
            self.close()
            raise
        self._deadline = deadline

    def close(self) -> None:
        """Ends the agent's part: at the run's end the last beat (done), then the ports and
        the node are released. Closing before the run's end leaves the agent's place (the
        run stops, naming it). Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        # Done (phase 2) only at the run's end: an agent that leaves before it (an error, a
        # loop left early) must not say so, or the run would wait for it; without the beat the
        # supervisor takes its exit for what it is and stops the run, naming it.
        ended = self._outcome is not None
        if not ended:
            self._outcome = Outcome("gone" if self._gone() else "closed", self._last_tick, self._answered)
        if self._beater is not None and ended:
            self._beater.done()
        self._ports.release(self._gone())
        if self._beater is not None:
            self._beater.close()
        self._tidy()

    def __enter__(self) -> "Agent":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- the protocol's steps (the `_` methods a test may override to misbehave) --------

    def _declaration(self) -> dict:
        """The declaration this agent claims its index with."""
        return declaration(
            self.run_id,
            self.index,
            name=self.name,
            version=self.version,
            language=self.language,
            scenario_sha256=self._sha,
        )

    def _frame(self, state: State, c: Control) -> tuple:
        """The fields of the `hmas_Control` answering `state`, in wire order."""
        return (
            state.tick,
            self.index,
            0,
            *c.coupling,
            *c.u,
            *c.w,
            c.phi_min,
            state.woke_ns,
            0,  # sent_ns, filled in by _publish
        )

    def _check(self, c: Control, tick: int) -> Control:
        """`c`, or BadControl when the plant would refuse it (not finite, phi_min NaN)."""
        for what in ("coupling", "u", "w"):
            v = getattr(c, what)
            if not all(math.isfinite(x) for x in v):
                raise BadControl(
                    f"agent {self.agent} of run {self.run_id}: the control for tick {tick} "
                    f"has a {what} that is not finite: {list(v)}"
                )
        if math.isnan(c.phi_min):
            raise BadControl(f"agent {self.agent} of run {self.run_id}: the control for tick {tick} has phi_min NaN")
        return c

    # ---- internals ----------------------------------------------------------------------

    def _vector(self, v: Any, what: str) -> tuple[float, float, float]:
        """`v` as three floats (a vector of dim components gets zeros appended)."""
        a = np.asarray(v, dtype=np.float64).reshape(-1)
        if a.shape[0] == self.model.dim and a.shape[0] < 3:
            a = np.concatenate([a, np.zeros(3 - a.shape[0])])
        if a.shape != (3,):
            raise BadControl(
                f"agent {self.agent}: {what} has {a.shape[0]} components, want 3 or {self.model.dim}"
            )
        if self.model.dim == 2 and a[2] != 0.0:
            raise BadControl(f"agent {self.agent}: {what} has a third component {a[2]} in a 2D scenario")
        return float(a[0]), float(a[1]), float(a[2])

    def _control_of(self, out: ControlLike) -> Control:
        """A law's answer as a [`Control`] of three-float tuples."""
        if isinstance(out, Control) or all(hasattr(out, k) for k in ("coupling", "u", "w", "phi_min")):
            parts = (out.coupling, out.u, out.w, out.phi_min)
        elif isinstance(out, (tuple, list)) and len(out) == 4 and np.ndim(out[0]) == 1:
            parts = tuple(out)
        else:
            return Control((0.0, 0.0, 0.0), self._vector(out, "u"), (0.0, 0.0, 0.0), math.inf)
        coupling, u, w, phi_min = parts
        return Control(
            self._vector(coupling, "coupling"),
            self._vector(u, "u"),
            self._vector(w, "w"),
            float(phi_min),
        )

    def _gone(self) -> bool:
        """Whether the run's directory is gone (removed by `hmas run`)."""
        try:
            st = os.stat(self.root / "info")
        except OSError:
            return True
        return (st.st_dev, st.st_ino) != self._info_id

    def _tidy(self) -> None:
        """After the run is gone: removes the empty directories iceoryx2 may have made anew
        under the run's root path for this process's ports (nothing that holds a file)."""
        if not self._gone() or not self.root.is_dir():
            return
        for dirpath, _dirs, _files in os.walk(self.root, topdown=False):
            try:
                os.rmdir(dirpath)
            except OSError:
                pass

    def _beat(self, phase: int) -> None:
        if self._beater is not None:
            self._beater.beat(phase)

    def _config(self):
        import iceoryx2 as iox2

        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(f"hmas_{self.run_id}_")
        config.global_cfg.root_path = iox2.Path.new(str(self.root).rstrip("/") + "/")
        return config

    def _open(self, deadline: int) -> None:
        """Makes the node `agent-<index>` and opens the run's services (retrying while they
        do not exist yet), then this agent's ports."""
        import iceoryx2 as iox2

        p = self._ports
        p.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(self.process_name))
            .config(self._config())
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        overflow = self.info.realtime
        node = p.node

        def pubsub(name: str, payload, header=None):
            b = node.service_builder(iox2.ServiceName.new(name)).publish_subscribe(iox2.Slice[payload])
            if header is not None:
                b = b.user_header(header)
            return b.enable_safe_overflow(overflow).open()

        def event(name: str):
            return node.service_builder(iox2.ServiceName.new(name)).event().open()

        state = self._retry(lambda: pubsub("state", AgentState, StateHeader), deadline, "state")
        control = self._retry(lambda: pubsub("control", ControlFrame), deadline, "control")
        state_ready = self._retry(lambda: event("state.ready"), deadline, "state.ready")
        control_ready = self._retry(lambda: event("control.ready"), deadline, "control.ready")
        hello = self._retry(lambda: event("hello"), deadline, "hello")
        p.services = [state, control, state_ready, control_ready, hello]
        p.subscriber = state.subscriber_builder().create()
        p.listener = state_ready.listener_builder().create()
        p.publisher = control.publisher_builder().initial_max_slice_len(1).create()
        p.control_ready = control_ready.notifier_builder().create()
        p.hello = hello.notifier_builder().create()

    def _retry(self, open_fn: Callable[[], Any], deadline: int, what: str):
        """`open_fn()`, retried while the service does not exist yet (beating meanwhile)."""
        while True:
            try:
                return open_fn()
            except Exception as e:  # iceoryx2's *OpenError
                if "DoesNotExist" not in str(e):
                    if self._gone():
                        raise RunGone(self.run_id, self.agent, self.root) from None
                    raise AgentError(
                        f"agent {self.agent} of run {self.run_id}: cannot open the service {what}: {e}"
                    ) from None
            self._waited(deadline, f"service `{what}`", first=True)
            time.sleep(0.001)

    def _waited(self, deadline: int | None, what: str, *, first: bool) -> str | None:
        """The checks of a wait: beats; a refusal raises [`Refused`]; before the first state
        the run's directory gone raises [`RunGone`] and the deadline [`RunTimeout`]; after
        it, returns `gone` when the run's directory is gone."""
        self._beat(PHASE_WAITING)
        # A refusal is looked for after the first state too: hmas may take the first
        # state's answer before it has read the declaration.
        refused = self.root / "refused" / f"agent-{self.index}"
        try:
            reason = refused.read_text(encoding="utf-8").strip()
        except FileNotFoundError:
            reason = None
        except OSError as e:
            reason = f"(its reason could not be read: {e})"
        if reason is not None:
            raise Refused(self.run_id, self.agent, reason)
        if self._gone():
            if first:
                raise RunGone(self.run_id, self.agent, self.root)
            return "gone"
        if deadline is not None and time.monotonic_ns() > deadline:
            raise RunTimeout(
                f"agent {self.agent} of run {self.run_id}: no {what} within {self.timeout:g} s"
            )
        return None

    def _say(self, barrier: str) -> None:
        """Creates the empty file `<root>/<barrier>/agent-<index>`, then notifies `hello`."""
        directory = self.root / barrier
        try:
            directory.mkdir(mode=0o700)
        except FileExistsError:
            pass
        fd = os.open(directory / self.process_name, os.O_WRONLY | os.O_CREAT, 0o600)
        os.close(fd)
        self._ports.hello.notify()

    def _next_sample(self):
        """The next state sample to answer (in real time the newest, older ones skipped), or
        None when the run's directory is gone (the end recorded)."""
        sub, listener = self._ports.subscriber, self._ports.listener
        first = not self._attached
        deadline = self._deadline if first else None
        start = time.monotonic_ns()
        next_check = start
        import iceoryx2 as iox2

        slice_ = iox2.Duration.from_micros(_SLICE_US)
        while True:
            sample = sub.receive()
            if sample is not None:
                if self.info.realtime:
                    while (newer := sub.receive()) is not None:
                        sample.delete()
                        sample = newer
                return sample
            self._beat(PHASE_WAITING)
            now = time.monotonic_ns()
            if now >= next_check:
                next_check = now + (_FIRST_CHECK_NS if first else _CHECK_NS)
                if self._waited(deadline, "first state (State(0))", first=first) == "gone":
                    self._end("gone")
                    return None
            if now - start < self._spin:
                os.sched_yield()
            else:
                listener.timed_wait(slice_)

    def _await_final(self) -> None:
        """After the horizon's answer: waits up to [`_FINAL`] s for the plant's final frame,
        which follows once the plant holds every control of the horizon, so that this
        process's exit takes no CPU from an agent still answering or from the plant
        (docs/protocol.md, "The end of a run")."""
        import iceoryx2 as iox2

        sub, listener = self._ports.subscriber, self._ports.listener
        slice_ = iox2.Duration.from_micros(_SLICE_US)
        deadline = time.monotonic() + _FINAL
        while time.monotonic() < deadline and not self._gone():
            sample = sub.receive()
            if sample is not None:
                sample.delete()
                return
            listener.timed_wait(slice_)

    def _state_of(self, sample, woke: int) -> State | None:
        """The [`State`] of a sample, or None when it ends the run (status not 0)."""
        h = sample.user_header().contents
        if bytes(h.scenario_hash) != self._hash:
            raise OtherScenario(self.run_id, self.agent, int(h.tick), bytes(h.scenario_hash).hex(), self._sha)
        if h.status != STATUS_RUNNING:
            self._end("cut-off" if h.status == STATUS_CUT_OFF else "over")
            return None
        # The element count from the sample's header, not `payload()`: the 0.10 bindings give
        # a slice of the payload's byte length there (iceoryx2 issue #1533).
        n = int(sample.header.number_of_elements)
        if n != self.info.agents:
            raise AgentError(f"agent {self.agent} of run {self.run_id}: a state of {n} agents, the run has {self.info.agents}")
        buf = (ctypes.c_double * (3 * n)).from_address(sample.payload_ptr)
        positions = np.frombuffer(buf, dtype=np.float64).reshape(n, 3)
        positions.flags.writeable = False
        self._beat(PHASE_COMPUTING)
        return State(h, positions, woke, self.index)

    def _publish(self, fields: tuple) -> None:
        """Loans a `control` sample of one element, writes `fields` into it, sends it and
        notifies `control.ready`; after the first, says `attached`."""
        p = self._ports
        uninit = p.publisher.loan_slice_uninit(1)
        _CONTROL.pack_into(
            (ctypes.c_char * _CONTROL.size).from_address(uninit.payload_ptr),
            0,
            *fields[:-1],
            time.monotonic_ns(),
        )
        uninit.assume_init().send()
        p.control_ready.notify()
        tick = int(fields[0])
        self._last_tick = tick
        self._answered += 1
        if self._beater is not None:
            self._beater.tick = tick
        self._beat(PHASE_WAITING)
        if not self._attached:
            self._attached = True
            self._say("attached")

    def _end(self, reason: str) -> None:
        """Notes how the run ended for the agent."""
        if self._outcome is None:
            self._outcome = Outcome(reason, self._last_tick, self._answered)
