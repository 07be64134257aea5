"""What a run did: one record per executed vertex, the final pose, what was said, the outcome.

Every run builds a `Trace`; `teachbot run --trace FILE` writes it as JSON (`Trace.to_dict()`):
    {"format": "teachbot-trace", "version": 1, "task": NAME, "robot": NAME,
     "outcome": "completed"|"shutdown"|"stopped"|"budget"|"error", "reason": TEXT,
     "steps": [{"step": 0, "vertex": 0, "type": "DoUntil", "action": {...}, "until": {...},
                "condition": null, "result": "condition held", "detail": "...",
                "t_start": 12.0, "t_end": 15.3, "pose": {"x", "y", "theta"}, "next": 1}, ...],
     "final_pose": {"x", "y", "theta"}, "said": ["..."], "wavs": ["..."],
     "revisions": [{"vertex": 2, "old": {...}, "new": {...}}], "saved": PATH|null,
     "sim_time_s": 42.0}
Times are sim seconds (`state.t`); poses are odometry (the executor never reads ground truth).
Actions, conditions and the revisions' vertices are the task file's JSON (graph/codec.py).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path

from graph.store import atomic_write

TRACE_FORMAT = "teachbot-trace"
TRACE_VERSION = 1


class Outcome(StrEnum):
    """How a run ended. Only ERROR makes `teachbot run` exit non-zero."""

    COMPLETED = "completed"  # walked off the end of the graph
    SHUTDOWN = "shutdown"  # executed a Shutdown action
    STOPPED = "stopped"  # e-stop, a stop request, Ctrl-C, or the user ended correction mode
    BUDGET = "budget"  # the step or sim-time budget ran out
    ERROR = "error"  # the robot went away, refused or failed a motion


class StepStatus(StrEnum):
    """What one vertex did."""

    DONE = "done"  # an open-loop move finished
    SAID = "said"
    HELD = "condition held"  # a closed-loop action stopped because its condition holds
    BOUND = "bound reached"  # a closed-loop action stopped at its bound
    TRUE = "true"
    FALSE = "false"
    JUMPED = "jumped"
    SHUTDOWN = "shutdown"
    INTERRUPTED = "interrupted"  # stopped, e-stopped or out of budget in the middle
    FAILED = "failed"  # the robot refused or could not finish the motion


@dataclass(frozen=True)
class StepRecord:
    step: int  # 0-based count of executed vertices in this run
    vertex: int
    type: str
    result: StepStatus
    t_start: float  # sim s
    t_end: float  # sim s
    pose: dict  # odometry after the step
    next: int | None
    action: dict | None = None
    until: dict | None = None
    condition: dict | None = None
    detail: str = ""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["result"] = str(self.result)
        return d


def step_line(record: StepRecord | dict, values: bool = False) -> str:
    """One line for an executed vertex, from its record or the record's JSON (a step event's):
    `[   12.00 s] vertex 2 DoUntil move -> condition held`, the word being the action's
    primitive or the condition's predicate. `values` adds the action's or condition's non-zero
    values, the until condition and the detail."""
    r = record.to_dict() if isinstance(record, StepRecord) else record
    what = r.get("action") or r.get("condition") or {}
    words = [f"[{r['t_start']:8.2f} s] vertex {r['vertex']} {r['type']}",
             what.get("primitive") or what.get("predicate") or ""]
    if values:
        words.append(", ".join(f"{k}={v}" for k, v in what.items()
                               if k != "primitive" and v not in (None, 0, 0.0, False)))
        if r.get("until"):
            u = r["until"]
            words.append(f"until landmark {u['landmark']} {'not ' if u['negate'] else ''}"
                         f"{u['predicate']}" + (f" {u['value']:g}" if u["value"] is not None
                                                 else ""))
    line = " ".join(w for w in words if w) + f" -> {r['result']}"
    return line + (f" ({r['detail']})" if values and r.get("detail") else "")


@dataclass
class Trace:
    task: str | None
    robot: str
    steps: list[StepRecord] = field(default_factory=list)
    said: list[str] = field(default_factory=list)
    wavs: list[str] = field(default_factory=list)
    revisions: list[dict] = field(default_factory=list)
    outcome: Outcome | None = None
    reason: str = ""
    final_pose: dict | None = None
    saved: str | None = None
    sim_time_s: float = 0.0  # sim time spent executing steps (not waiting for answers)

    def to_dict(self) -> dict:
        return {"format": TRACE_FORMAT, "version": TRACE_VERSION, "task": self.task,
                "robot": self.robot, "outcome": str(self.outcome) if self.outcome else None,
                "reason": self.reason, "steps": [s.to_dict() for s in self.steps],
                "final_pose": self.final_pose, "said": list(self.said), "wavs": list(self.wavs),
                "revisions": list(self.revisions), "saved": self.saved,
                "sim_time_s": round(self.sim_time_s, 4)}

    def write(self, path: Path) -> None:
        """Write the JSON atomically, as the task library saves a task (graph.store)."""
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        atomic_write(Path(path), text.encode("utf-8"))
