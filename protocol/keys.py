"""Every Zenoh key expression torc uses. Nothing else spells a key.

Layout: ``torc/<ns>/<service>/<endpoint>``; liveliness tokens live under
``torc/<ns>/alive/<service>/<instance>``. `<ns>` is the cell (one robot and its services).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.errors import ConfigError

ROOT = "torc"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")

# Services and their endpoints.
SIM, PERCEPTION, GRASP, MOTION, PLANNER, VLM, SEGMENTER = (
    "sim",
    "perception",
    "grasp",
    "motion",
    "planner",
    "vlm_gateway",
    "segmenter",  # the GPU server's learned segmentation (perception's `remote` backend)
)
SERVICES = (SIM, PERCEPTION, GRASP, MOTION, PLANNER, VLM, SEGMENTER)

HEALTH = "health"
SIM_OBSERVE, SIM_EXECUTE, SIM_RESET, SIM_EPISODE = "observe", "execute", "reset", "episode"
SIM_STATE = "state"  # privileged ground truth
SIM_SCENE = "scene"  # privileged: the loaded scene file
PERCEIVE = "perceive"
GRASP_PLAN = "plan"
MOTION_PICK, MOTION_MOVE = "pick", "move"
PLANNER_RUN, PLANNER_SET_POLICY, PLANNER_EVENTS = "run_episode", "set_policy", "events"
PLANNER_RECORD = "record"  # every bus message of an episode asked to be recorded
POLICY_SELECT = "select"
HUMAN = "human"  # the HUMAN policy's name; its service is ``policy/human``
HUMAN_PROMPT, HUMAN_PENDING, HUMAN_ANSWER = "prompt", "pending", "answer"
CONSOLE = "console"  # the web console (a viewer with controls)
CELL = "cell"  # a benchmark cell a host announces (`torc cell`): health only
VLM_GENERATE = "generate"
SEGMENT = "segment"


def check_name(value: str, what: str) -> str:
    """Validate a key segment (namespace, service, instance, policy name)."""
    if not _NAME.match(value):
        raise ConfigError(
            f"{what} {value!r} must be letters, digits, '_' or '-' (it becomes a key segment)"
        )
    return value


def policy_service(name: str) -> str:
    """Service name of selection policy `name` (its keys sit under ``policy/<name>``)."""
    return f"policy/{check_name(name, 'policy name')}"


@dataclass(frozen=True)
class Keys:
    """Key expressions of one cell.

    Args:
        ns: the cell's namespace.
    """

    ns: str

    def __post_init__(self) -> None:
        check_name(self.ns, "namespace")

    def endpoint(self, service: str, endpoint: str) -> str:
        """``torc/<ns>/<service>/<endpoint>``."""
        return f"{ROOT}/{self.ns}/{service}/{endpoint}"

    def policy_select(self, policy: str) -> str:
        """``torc/<ns>/policy/<policy>/select``."""
        return self.endpoint(policy_service(policy), POLICY_SELECT)

    def policies_select(self) -> str:
        """Wildcard matching every policy's select endpoint."""
        return f"{ROOT}/{self.ns}/policy/*/{POLICY_SELECT}"

    def human_prompt(self) -> str:
        """``torc/<ns>/policy/human/prompt``: the HUMAN policy publishes each question here."""
        return self.endpoint(policy_service(HUMAN), HUMAN_PROMPT)

    def human_pending(self) -> str:
        """``torc/<ns>/policy/human/pending``: the open question, for a console that joins late."""
        return self.endpoint(policy_service(HUMAN), HUMAN_PENDING)

    def human_answer(self) -> str:
        """``torc/<ns>/policy/human/answer``: a person's choice for an open question."""
        return self.endpoint(policy_service(HUMAN), HUMAN_ANSWER)

    def events(self) -> str:
        """The executive's step-event stream."""
        return self.endpoint(PLANNER, PLANNER_EVENTS)

    def record(self) -> str:
        """The executive's stream of recorded bus messages (`m.BusRecord`)."""
        return self.endpoint(PLANNER, PLANNER_RECORD)

    def alive(self, service: str, instance: str) -> str:
        """Liveliness token of one service instance."""
        return f"{ROOT}/{self.ns}/alive/{service}/{check_name(instance, 'instance')}"

    def alive_all(self) -> str:
        """Wildcard over every liveliness token of this cell."""
        return f"{ROOT}/{self.ns}/alive/**"

    def parse_alive(self, key: str) -> tuple[str, str]:
        """(service, instance) of a liveliness key from `alive_all`."""
        prefix = f"{ROOT}/{self.ns}/alive/"
        if not key.startswith(prefix):
            raise ConfigError(f"{key!r} is not a liveliness key of namespace {self.ns!r}")
        service, _, instance = key[len(prefix) :].rpartition("/")
        return service, instance


def alive_all_namespaces() -> str:
    """Wildcard over every liveliness token of every cell on the router."""
    return f"{ROOT}/*/alive/**"
