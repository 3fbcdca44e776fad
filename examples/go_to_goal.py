#!/usr/bin/env python3
"""Go to goal, in Python, with the neighbours each robot senses.

Every robot heads for its place at its team's goal. A robot it senses ahead
deflects it to its right, so that two teams crossing pass each other
right-hand side; from each one closer than `CLEARANCE` the motion towards
it is taken out and a push away added (one neighbour after the other, so a
robot hemmed in on several sides may still edge towards one of them: the
server's separation stop is the backstop). The server
clamps speed and acceleration and stops robots that come too close, but a
controller should not rely on that.

    swarmrig run --config configs/virtual-rig.toml --controller external &
    python examples/go_to_goal.py configs/virtual-rig.toml

The same script runs against `swarmrig run --sim` (a simulation, here as fast
as it answers with `--speed max`) and against the robots.
"""

from __future__ import annotations

import math
import sys

import swarmrig

GAIN = 1.0  # 1/s towards the target
CLEARANCE = 0.14  # m: no motion towards a neighbour closer than this
PUSH = 0.5  # m/s per metre inside the clearance, away from it
AHEAD = 0.35  # m: a robot ahead within this deflects to the right
SWERVE = 0.8  # how much of the speed turns to the right, at contact


def wanted(r: swarmrig.Robot, near: list[swarmrig.Robot], world: swarmrig.World) -> tuple[float, float]:
    """The velocity robot `r` would like, before the acceleration limit."""
    tx, ty = r.target
    dx, dy = tx - r.x, ty - r.y
    dist = math.hypot(dx, dy)
    if dist < 1e-9:
        return (0.0, 0.0)
    speed = min(world.max_speed, GAIN * dist)
    ux, uy = dx / dist, dy / dist
    vx, vy = speed * ux, speed * uy
    # A robot ahead, nearer than the target: keep right (both of a head-on pair do).
    for n in near:
        ox, oy = n.x - r.x, n.y - r.y
        d = math.hypot(ox, oy)
        if 1e-9 < d < min(AHEAD, dist + 0.1) and ox * ux + oy * uy > 0.5 * d:
            k = SWERVE * speed * (AHEAD - d) / AHEAD
            vx, vy = vx + k * uy, vy - k * ux
    # Too close: nothing towards the neighbour, and a push away from it.
    for n in near:
        ox, oy = n.x - r.x, n.y - r.y
        d = math.hypot(ox, oy)
        if 1e-9 < d < CLEARANCE:
            ex, ey = ox / d, oy / d
            towards = vx * ex + vy * ey
            if towards > 0:
                vx, vy = vx - towards * ex, vy - towards * ey
            k = PUSH * (CLEARANCE - d)
            vx, vy = vx - k * ex, vy - k * ey
    s = math.hypot(vx, vy)
    if s > world.max_speed:
        vx, vy = vx * world.max_speed / s, vy * world.max_speed / s
    return (vx, vy)


def ramp(v: tuple[float, float], last: tuple[float, float], world: swarmrig.World) -> tuple[float, float]:
    """At most `max_accel` away from the velocity the server passed on last
    tick (it would clamp anything more)."""
    ax, ay = v[0] - last[0], v[1] - last[1]
    room = world.max_accel * world.dt
    a = math.hypot(ax, ay)
    if a > room:
        ax, ay = ax * room / a, ay * room / a
    return (last[0] + ax, last[1] + ay)


def main(config: str) -> None:
    with swarmrig.connect(config) as rig:
        while rig.running():
            world = rig.step()
            cmds = {r.name: ramp(wanted(r, world.neighbours(r), world), r.commanded, world) for r in world.robots}
            rig.set_velocities(cmds)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "configs/virtual-rig.toml")
