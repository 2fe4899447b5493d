"""A T-MPC worker process (started by services/mpcc/tmpc.py with subprocess): holds a
PlannerBank and answers on stdout, one length-prefixed pickle per request read from stdin:
("init", config, world, indices, unguided) -> "ready"; ("reset",) -> "ok";
("solve", TickProblem) -> [PlannerOutcome]; ("close",) or end of input -> exit.

stdout is kept for the answers alone (anything a library prints goes to stderr)."""
from __future__ import annotations

import os
import sys


def main() -> int:
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    inp = sys.stdin.buffer
    from services.mpcc.tmpc import PlannerBank, read_frame, write_frame
    bank = None
    while True:
        msg = read_frame(inp)
        if msg is None or msg[0] == "close":
            return 0
        if msg[0] == "init":
            _, config, world, indices, unguided = msg
            bank = PlannerBank(config, world, indices, unguided)
            write_frame(out, "ready")
        elif msg[0] == "reset":
            bank.reset()
            write_frame(out, "ok")
        elif msg[0] == "solve":
            write_frame(out, bank.solve(msg[1]))


if __name__ == "__main__":
    sys.exit(main())
