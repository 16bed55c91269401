"""The paper's law (4)-(7) with the obstacle term (33)/(34), as an external agent of an hmas run.

    hmas run scenarios/paper-fig3.toml --external agent:2      # prints the run id, waits
    python python/examples/paper_law.py --run ID --agent 2

It sends what hmas's own agent sends (hmas_agent.laws.PaperLaw), so a lockstep run records
what `hmas sim` records, to rounding. Exits 0 when the run came to its end.
"""

from __future__ import annotations

import argparse
import sys

from hmas_agent import Agent, AgentError
from hmas_agent.laws import PaperLaw


def main() -> int:
    p = argparse.ArgumentParser(description="Take agent I's place in an hmas run (started with --external agent:I) with the paper's law.")
    p.add_argument("--run", required=True, metavar="ID", help="the run id hmas run printed")
    p.add_argument("--agent", required=True, type=int, metavar="I", help="the agent number, from 1")
    p.add_argument("--base", default="/tmp/hmas", metavar="DIR", help="where the runs live (default /tmp/hmas)")
    args = p.parse_args()
    try:
        with Agent(args.run, args.agent, base=args.base, version="1.0") as agent:
            outcome = agent.run(PaperLaw(agent.model, agent.index))
    except (AgentError, NotImplementedError, ValueError) as e:
        print(f"paper_law.py: {e}", file=sys.stderr)
        return 1
    print(f"paper_law.py: agent {args.agent}: {outcome.reason} after {outcome.answered} states", file=sys.stderr)
    return 0 if outcome.completed else 1


if __name__ == "__main__":
    sys.exit(main())
