"""`python -m hmas_agent`: run a law of this package as an external agent of a run.

It exists so that joining a run needs no script of one's own: `python -m hmas_agent --run ID
--agent 2` takes agent 2's place in the run `hmas run SCENARIO --external agent:2` started,
with the paper's law, and exits 0 when the run came to its end.
"""

from __future__ import annotations

import argparse
import sys

from . import __version__
from .agent import Agent
from .errors import AgentError
from .run import DEFAULT_BASE

LAWS = ("paper",)


def parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(
        prog="python -m hmas_agent",
        description=(
            "Take agent I's place in an hmas run started with "
            "`hmas run SCENARIO --external agent:I` (docs/protocol.md, version 1), and answer "
            "every state with a law of this package until the run ends. Exits 0 when the run "
            "came to its end (its horizon), 1 when it was cut off or could not be joined "
            "(the reason on stderr)."
        ),
    )
    p.add_argument("--run", required=True, metavar="ID", help="the run id `hmas run` printed (e.g. 41237-9f3a0c11)")
    p.add_argument("--agent", required=True, type=int, metavar="I", help="the agent number, from 1, as in --external agent:I")
    p.add_argument("--base", default=str(DEFAULT_BASE), metavar="DIR", help=f"where the runs live (hmas run --base; default {DEFAULT_BASE})")
    p.add_argument(
        "--law",
        choices=LAWS,
        default="paper",
        help="the law: paper, the paper's (4)-(7) with the obstacle term (33)/(34), as hmas's own agent computes it (default)",
    )
    p.add_argument("--timeout", type=float, default=30.0, metavar="S", help="how long to wait for the run and its first state, s (default 30)")
    p.add_argument("--version", action="version", version=f"hmas_agent {__version__}")
    return p


def main(argv: list[str] | None = None) -> int:
    """Runs the command line `argv`; the exit code."""
    args = parser().parse_args(argv)
    from .laws import PaperLaw

    try:
        with Agent(args.run, args.agent, base=args.base, name=f"hmas_agent --law {args.law}", timeout=args.timeout) as agent:
            law = PaperLaw(agent.model, agent.index)
            outcome = agent.run(law)
    except (AgentError, NotImplementedError, ValueError) as e:
        print(f"hmas_agent: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    if not outcome.completed:
        print(f"hmas_agent: agent {args.agent} of run {args.run}: the run ended early ({outcome.reason}, last tick {outcome.tick})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
