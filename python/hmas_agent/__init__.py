"""hmas_agent: your own agent in an hmas run.

`hmas run SCENARIO --external agent:I` starts every process of a run but agent I, and waits
for a process that follows the agent protocol (docs/protocol.md, version 1) to take its
place. This package is that process's side of the protocol, for a law written in Python:

    from hmas_agent import Agent
    from hmas_agent.laws import PaperLaw

    with Agent("41237-9f3a0c11", 2) as agent:        # the run id hmas run printed; agent 2
        agent.run(PaperLaw(agent.model, agent.index))

Modules: `frames` (the wire), `run` (finding a run), `model` (model.json), `claim` (the
declaration), `beats` (liveness), `agent` (the loop), `laws` (the paper's law in numpy),
`obstacles` (the fields (34)/(36) of model.json's obstacles),
`errors`.
"""

__version__ = "0.1.0"

from .agent import Agent, Control, Outcome, State  # noqa: E402
from .errors import (  # noqa: E402
    AgentError,
    AlreadyClaimed,
    BadControl,
    NotExternal,
    OtherScenario,
    ProtocolMismatch,
    Refused,
    RunGone,
    RunNotFound,
    RunTimeout,
    UnsupportedLink,
)
from .frames import PROTOCOL, STATUS_CUT_OFF, STATUS_OVER, STATUS_RUNNING  # noqa: E402
from .model import Model, load_model  # noqa: E402
from .run import DEFAULT_BASE, RunInfo, find_run  # noqa: E402

__all__ = [
    "__version__",
    "Agent",
    "Control",
    "Outcome",
    "State",
    "Model",
    "load_model",
    "RunInfo",
    "find_run",
    "DEFAULT_BASE",
    "PROTOCOL",
    "STATUS_RUNNING",
    "STATUS_OVER",
    "STATUS_CUT_OFF",
    "AgentError",
    "AlreadyClaimed",
    "BadControl",
    "NotExternal",
    "OtherScenario",
    "ProtocolMismatch",
    "Refused",
    "RunGone",
    "RunNotFound",
    "RunTimeout",
    "UnsupportedLink",
]
