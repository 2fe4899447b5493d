"""What `gmpcc go`, `cancel` and `status` share: a Zenoh link to the robot bridge's missions.

A request (`Mission` on mission/goal) is published and repeated every `RESEND_S` until the
bridge's answer (a `MissionStatus` whose request_id is the request's id) arrives: the bridge
answers a repeated id again and changes nothing, so a request lost while the tool's session was
still being matched to the bridge costs one repeat, never a second mission.
"""
from __future__ import annotations

import argparse
import json
import time
import uuid

from common import codec, keys
from common.messages import Mission, MissionStatus, RobotState
from common.runtime.client import Client
from common.runtime.session import SessionOptions

RESEND_S = 0.5                # repeat an unanswered request this often
EXIT_OK, EXIT_FAILED, EXIT_REFUSED, EXIT_NO_BRIDGE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
ENDED = ("succeeded", "aborted", "cancelled")


def new_id(prefix: str) -> str:
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


def add_timeout_argument(p: argparse.ArgumentParser, default_s: float, what: str) -> None:
    p.add_argument("--timeout", type=float, default=default_s, metavar="S",
                   help=f"longest wait for {what} (default %(default)s s)")


def describe(status: MissionStatus) -> str:
    """One line for a person: 'mission go-1a2b active: 12.3 of 25.0 m, 12.7 m left'."""
    name = f"mission {status.id}" if status.id else "no mission"
    text = f"{name} {status.state}"
    if status.id and status.state != "refused":
        done = status.progress_m + status.remaining_m
        text += f": {status.progress_m:.1f} of {done:.1f} m, {status.remaining_m:.1f} m left"
    return text + (f" ({status.reason})" if status.reason else "")


def as_json(status: MissionStatus | None, robot: RobotState | None = None) -> str:
    out = {"mission": None if status is None else codec.to_plain(status)}
    if robot is not None:
        out["robot"] = {"x_m": robot.x_m, "y_m": robot.y_m, "heading_rad": robot.heading_rad,
                        "v_mps": robot.v_mps, "stamp_s": robot.stamp_s}
    return json.dumps(out)


class MissionLink:
    """A session on the namespace with the mission keys and the robot's state; a context
    manager that closes it."""

    def __init__(self, args: argparse.Namespace):
        self.client = Client(SessionOptions.from_args(args), args.ns)
        self._publish = self.client.publisher(keys.MISSION_GOAL)
        self._statuses = self.client.subscribe(keys.MISSION_STATUS, MissionStatus)
        self._states = self.client.subscribe(keys.ROBOT_STATE, RobotState)
        self.robot: RobotState | None = None
        self.pending: list[MissionStatus] = []     # statuses taken but not yet handed out

    def __enter__(self) -> "MissionLink":
        return self

    def __exit__(self, *exc) -> None:
        self.client.close()

    def _take(self, timeout_s: float) -> list[MissionStatus]:
        got = self.pending + self._statuses.take(timeout_s)
        self.pending = []
        for s in self._states.take():
            self.robot = s
        return got

    def request(self, msg: Mission, timeout_s: float, stop=None) -> MissionStatus | None:
        """Publish `msg` until the bridge answers it; the answer, or None after timeout_s (or
        when `stop`, a threading.Event, is set). Statuses after the answer stay pending."""
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            if time.monotonic() >= next_send:
                self._publish(msg)
                next_send = time.monotonic() + RESEND_S
            got = self._take(0.05)
            for i, status in enumerate(got):
                if status.request_id == msg.id:
                    self.pending = got[i + 1:]
                    return status
        return None

    def next_status(self, timeout_s: float, stop=None,
                    mission_id: str | None = None) -> MissionStatus | None:
        """The next status (of `mission_id` if given, refusals of other requests skipped), or
        None after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            got = self._take(0.05)
            for i, status in enumerate(got):
                if status.state != "refused" and (mission_id is None or status.id == mission_id
                                                  or status.request_id == mission_id):
                    self.pending = got[i + 1:]
                    return status
        return None

    def robot_state(self, timeout_s: float) -> RobotState | None:
        """The newest robot state, waiting up to timeout_s for one."""
        deadline = time.monotonic() + timeout_s
        self._take(0.0)
        while self.robot is None and time.monotonic() < deadline:
            self.pending += self._statuses.take(0.0)
            for s in self._states.take(0.05):
                self.robot = s
        return self.robot

    def wait_at_rest(self, timeout_s: float, rest_mps: float = 0.02,
                     after_s: float = 0.0) -> RobotState | None:
        """The first robot state stamped after `after_s` with |v| <= rest_mps, or None."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.pending += self._statuses.take(0.0)
            for s in self._states.take(0.05):
                self.robot = s
                if s.stamp_s >= after_s and abs(s.v_mps) <= rest_mps:
                    return s
        return None
