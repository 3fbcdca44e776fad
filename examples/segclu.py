#!/usr/bin/env python3
"""SEG-CLU, the dissertation's segregated clustering (eqs. 3.2-3.7), in Python.

Each robot is a double integrator driven by the differential potential over
the robots it senses (virtual neighbour sensing, eq. 4.9):

    u_i = -sum_j grad U_ij(|q_ij|) - sum_j (v_i - v_j)                   (3.2)
    U_ij = alpha (1/2 (|q_ij| - d_ij)^2 + ln |q_ij| + d_ij / |q_ij|)     (3.3)
    d_ij = d_AA for robots of one team, d_AB > d_AA otherwise            (3.5)

so that robots of one team gather at spacing d_AA and teams keep d_AB
apart. v_i is the velocity the server passed on last tick (`commanded`),
so the integrator's state is what the robot was told; the velocity sent is
v_i + u_i dt, kept inside the speed and acceleration limits here (the
server would clamp it). v_j is a neighbour's `commanded` velocity when this
script drives it, the tracker's estimate otherwise. The lengths are at lab
scale for e-pucks (the dissertation's simulations use d_AA = 2, d_AB = 5).
ALPHA, D_AA and D_AB were chosen in `swarmrig run --sim` on the virtual rig
with the robots on a 4 x 3 grid in reading order, each row A B A B (the
test, tests/it/external.rs, starts them from a checkerboard: rows
alternating A B A B and B A B A).

    swarmrig run --config configs/virtual-rig.toml --controller external &
    python examples/segclu.py configs/virtual-rig.toml
"""

from __future__ import annotations

import math
import sys

import swarmrig

ALPHA = 0.3
D_AA = 0.13  # m
D_AB = 0.45  # m


def force(r: float, d: float) -> float:
    """-dU/dr (eq. 3.3): negative beyond d, so that along q_ij = q_i - q_j
    it pulls robot i towards j, and positive (pushing i away) inside d."""
    return -ALPHA * (r - d + 1.0 / r - d / (r * r))


def velocity(n: swarmrig.Robot) -> tuple[float, float]:
    """v_j: what a robot this script drives was told, else the estimate."""
    return n.commanded if n.driven else (n.vx, n.vy)


def control(r: swarmrig.Robot, near: list[swarmrig.Robot]) -> tuple[float, float]:
    """u_i of eq. 3.2 over the sensed neighbours."""
    v = r.commanded
    ux = uy = 0.0
    for n in near:
        qx, qy = r.x - n.x, r.y - n.y
        dist = max(math.hypot(qx, qy), 1e-6)
        f = force(dist, D_AA if n.team == r.team else D_AB)
        vj = velocity(n)
        ux += f * qx / dist - (v[0] - vj[0])
        uy += f * qy / dist - (v[1] - vj[1])
    return (ux, uy)


def limited(v: tuple[float, float], u: tuple[float, float], world: swarmrig.World) -> tuple[float, float]:
    """v + u dt with |u| <= max_accel and |v + u dt| <= max_speed."""
    a = math.hypot(*u)
    if a > world.max_accel:
        u = (u[0] * world.max_accel / a, u[1] * world.max_accel / a)
    vx, vy = v[0] + u[0] * world.dt, v[1] + u[1] * world.dt
    s = math.hypot(vx, vy)
    if s > world.max_speed:
        vx, vy = vx * world.max_speed / s, vy * world.max_speed / s
    return (vx, vy)


def main(config: str) -> None:
    with swarmrig.connect(config) as rig:
        while rig.running():
            world = rig.step()
            cmds = {r.name: limited(r.commanded, control(r, world.neighbours(r)), world) for r in world.robots}
            rig.set_velocities(cmds)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "configs/virtual-rig.toml")
