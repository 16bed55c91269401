"""A law of one's own: the paper's formation law with the agent's speed command saturated.

    hmas run scenarios/paper-fig3.toml --external agent:2 --out run.mcap
    python python/examples/saturated.py --run ID --agent 2 [--max-speed 1.0]

The agent computes the paper's three terms (hmas_agent.laws.PaperLaw), adds them as the plant
would (v = coupling + u + c_i w) and, when ‖v‖ exceeds the maximum speed (--max-speed, 1.0
by default, in the scenario's length units per second), scales v down to it: an actuator
that cannot push harder. A saturated command goes in `u` (coupling and w zero), so the
recording shows it as the formation term; below the maximum the paper's control is sent as it
is. φ_min is the paper law's. In paper-fig3 agent 2
starts about 5 units from its place in the square with a command of about 3.2, so it is
saturated at the start and the recording differs from `hmas sim`'s.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from hmas_agent import Agent, AgentError, Control
from hmas_agent.laws import PaperLaw


def main() -> int:
    p = argparse.ArgumentParser(description="Take agent I's place in an hmas run (started with --external agent:I) with the paper's law, its speed command saturated at --max-speed.")
    p.add_argument("--run", required=True, metavar="ID", help="the run id hmas run printed")
    p.add_argument("--agent", required=True, type=int, metavar="I", help="the agent number, from 1")
    p.add_argument("--base", default="/tmp/hmas", metavar="DIR", help="where the runs live (default /tmp/hmas)")
    p.add_argument("--max-speed", type=float, default=1.0, metavar="V", help="the largest ‖coupling + u + c_i w‖ sent (default 1.0)")
    args = p.parse_args()
    if not (args.max_speed > 0 and math.isfinite(args.max_speed)):
        p.error(f"--max-speed {args.max_speed}: must be a positive number")
    saturated = 0
    try:
        with Agent(args.run, args.agent, base=args.base, version="1.0") as agent:
            paper = PaperLaw(agent.model, agent.index)
            c_i = float(agent.model.c[agent.index])

            def law(state):
                nonlocal saturated
                c = paper(state)
                v = np.asarray(c.coupling) + np.asarray(c.u) + c_i * np.asarray(c.w)
                speed = math.sqrt(float(v @ v))
                if speed <= args.max_speed:
                    return c  # the paper's control as it is
                saturated += 1
                return Control(u=v * (args.max_speed / speed), phi_min=c.phi_min)

            outcome = agent.run(law)
    except (AgentError, NotImplementedError, ValueError) as e:
        print(f"saturated.py: {e}", file=sys.stderr)
        return 1
    print(
        f"saturated.py: agent {args.agent}: {outcome.reason} after {outcome.answered} states, "
        f"{saturated} of them saturated at {args.max_speed:g}",
        file=sys.stderr,
    )
    return 0 if outcome.completed else 1


if __name__ == "__main__":
    sys.exit(main())
