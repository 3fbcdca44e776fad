#!/usr/bin/env python3
"""A controller that misbehaves on cue, for tests/it/external.rs.

It answers every world with a gentle go-to-target velocity (well inside the
limits), except:

  --silent FROM COUNT   the COUNT worlds from the FROM-th one it receives
                        (counting from 0) get no answer at all;
  --bad FROM COUNT      those worlds get an answer with a NaN velocity for the
                        first robot, 5 m/s for the second, and a robot name
                        the lab does not have.

Every world waited for goes to --log as a JSON line (tick, time, what was
done, the robots it was given to drive), and the end as {"did": "ended"}
with the tick of the server's last world (or null when it fell silent).
"""

from __future__ import annotations

import argparse
import json
import math

import swarmrig


def gentle(r: swarmrig.Robot, world: swarmrig.World) -> tuple[float, float]:
    dx, dy = r.target[0] - r.x, r.target[1] - r.y
    d = math.hypot(dx, dy)
    speed = min(0.5 * world.max_speed, d)
    want = (speed * dx / d, speed * dy / d) if d > 1e-9 else (0.0, 0.0)
    # Inside the acceleration limit from what the server passed on last tick.
    room = 0.5 * world.max_accel * world.dt
    ax, ay = want[0] - r.commanded[0], want[1] - r.commanded[1]
    a = math.hypot(ax, ay)
    if a > room:
        ax, ay = ax * room / a, ay * room / a
    return (r.commanded[0] + ax, r.commanded[1] + ay)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("--silent", nargs=2, type=int, default=(-1, 0))
    ap.add_argument("--bad", nargs=2, type=int, default=(-1, 0))
    ap.add_argument("--log", required=True)
    a = ap.parse_args()
    seen = 0
    last_tick = -1
    with open(a.log, "w") as log, swarmrig.connect(a.config) as rig:
        while rig.running():
            world = rig.step()
            if world.ended:
                # The server's end message comes as a world of its own (a tick
                # past the last); silence leaves the last world's.
                ended = world.tick if world.tick != last_tick and world.session != 0 else None
                log.write(json.dumps({"did": "ended", "tick": ended}) + "\n")
                break
            last_tick = world.tick
            if not world.wait:
                continue
            k, seen = seen, seen + 1
            if a.silent[0] <= k < a.silent[0] + a.silent[1]:
                did = "silent"
            elif a.bad[0] <= k < a.bad[0] + a.bad[1]:
                cmds: dict[str, tuple[float, float]] = {r.name: gentle(r, world) for r in world.robots}
                first, second = world.robots[0].name, world.robots[1].name
                cmds[first] = (math.nan, 0.0)
                cmds[second] = (5.0, 0.0)
                cmds["no-such-robot"] = (0.01, 0.0)
                rig.set_velocities(cmds)
                did = "bad"
            else:
                rig.set_velocities({r.name: gentle(r, world) for r in world.robots})
                did = "answered"
            robots = [r.name for r in world.robots]
            log.write(json.dumps({"tick": world.tick, "t": world.t, "did": did, "robots": robots}) + "\n")
            log.flush()


if __name__ == "__main__":
    main()
