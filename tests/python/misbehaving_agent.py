"""An external agent that misbehaves on purpose, for test_external_agent.py.

    python misbehaving_agent.py --run ID --agent I [--base DIR] --fault KIND [--at TICK]

It is hmas_agent's Agent with the paper's law, with one fault (KIND), through the Agent's
private hooks (`_declaration`, `_check`, `_frame`), which are not the package's public API:

* `none`: no fault (the paper's law);
* `nan`: at tick TICK a u of NaN (sent: the package's own check is skipped);
* `tick`: at TICK a control for tick TICK + 1;
* `index`: at TICK a control that names the next agent's index;
* `hash`, `protocol`, `run`: a declaration of another scenario hash, protocol version 2,
  another run id;
* `die`: at TICK the process exits (status 3) without a word;
* `raise`: at TICK the law raises (the process ends with its traceback, status 1);
* `hang`: at TICK the law spins for ever, without beating.

It prints `misbehaving_agent: <error or outcome>` on stderr and exits 0 when the run came to
its end, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from hmas_agent import Agent, AgentError
from hmas_agent.laws import PaperLaw

FAULTS = ("none", "nan", "tick", "index", "hash", "protocol", "run", "die", "raise", "hang")


class Misbehaving(Agent):
    """An Agent with one fault (see the module's doc)."""

    def __init__(self, *args, fault: str, at: int, **kwargs) -> None:
        self.fault, self.at = fault, at
        super().__init__(*args, **kwargs)

    def _declaration(self) -> dict:
        d = super()._declaration()
        if self.fault == "hash":
            d["scenario_sha256"] = "0" * 64
        elif self.fault == "protocol":
            d["protocol"] = 2
        elif self.fault == "run":
            d["run"] = "1-deadbeef"
        return d

    def _check(self, c, tick):
        return c if self.fault == "nan" else super()._check(c, tick)

    def _frame(self, state, c):
        f = list(super()._frame(state, c))
        if state.tick == self.at:
            if self.fault == "tick":
                f[0] = state.tick + 1
            elif self.fault == "index":
                f[1] = (self.index + 1) % self.info.agents
        return tuple(f)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True)
    p.add_argument("--agent", required=True, type=int)
    p.add_argument("--base", default="/tmp/hmas")
    p.add_argument("--fault", choices=FAULTS, default="none")
    p.add_argument("--at", type=int, default=50)
    p.add_argument("--timeout", type=float, default=30.0)
    args = p.parse_args()
    try:
        with Misbehaving(args.run, args.agent, base=args.base, fault=args.fault, at=args.at, timeout=args.timeout, name="misbehaving_agent.py") as agent:
            paper = PaperLaw(agent.model, agent.index)

            def law(state):
                c = paper(state)
                if state.tick == args.at:
                    if args.fault == "nan":
                        c.u = (math.nan, 0.0, 0.0)
                    elif args.fault == "die":
                        os._exit(3)
                    elif args.fault == "raise":
                        raise RuntimeError(f"the law broke at tick {state.tick}")
                    elif args.fault == "hang":
                        while True:
                            pass
                return c

            outcome = agent.run(law)
    except AgentError as e:
        print(f"misbehaving_agent: {e}", file=sys.stderr)
        return 1
    print(f"misbehaving_agent: {outcome}", file=sys.stderr)
    return 0 if outcome.completed else 1


if __name__ == "__main__":
    sys.exit(main())
