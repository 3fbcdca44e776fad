#!/usr/bin/env python3
"""SEG-CLU, the dissertation's segregated clustering (eqs. 3.2-3.7), in Python.

Each robot is a double integrator driven by the differential potential over
the robots it senses (virtual neighbour sensing, eq. 4.9):

    u_i = -sum_j grad U_ij(|q_ij|) - sum_j (v_i - v_j)                   (3.2)
    U_ij = alpha (1/2 (|q_ij| - d_ij)^2 + ln |q_ij| + d_ij / |q_ij|)     (3.3)
    d_ij = d_AA for robots of one team, d_AB > d_AA otherwise            (3.5)

so that robots of one team gather at spacing d_AA and teams keep d_AB
apart. The velocity sent is the integrated one, v_i += u_i dt, which the
server clamps to its speed and acceleration limits. The lengths are at lab
scale for e-pucks (the dissertation's simulations use d_AA = 2, d_AB = 4);
ALPHA, D_AA and D_AB were chosen in `swarmrig run --sim` on the virtual rig
with the two teams alternating on a 4 x 3 grid (the test,
tests/it/external.rs, starts them from another mixed layout).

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
    """-dU/dr: positive (attractive) beyond d, repulsive inside it (eq. 3.3)."""
    return -ALPHA * (r - d + 1.0 / r - d / (r * r))


def controller(r: swarmrig.Robot, near: list[swarmrig.Robot], dt: float, v: tuple[float, float]) -> tuple[float, float]:
    ux = uy = 0.0
    for n in near:
        qx, qy = r.x - n.x, r.y - n.y
        dist = max(math.hypot(qx, qy), 1e-6)
        d = D_AA if n.team == r.team else D_AB
        f = force(dist, d)
        ux, uy = ux + f * qx / dist, uy + f * qy / dist
        ux, uy = ux - (v[0] - n.vx), uy - (v[1] - n.vy)
    return (v[0] + ux * dt, v[1] + uy * dt)


def main(config: str) -> None:
    with swarmrig.connect(config) as rig:
        while rig.running():
            world = rig.step()
            cmds = {}
            for r in world.robots:
                # v_i is the velocity the server passed on last tick (after its
                # clamps; zero after a stop): the double integrator's state.
                vx, vy = controller(r, world.neighbours(r), world.dt, r.commanded)
                s = math.hypot(vx, vy)
                if s > world.max_speed:
                    vx, vy = vx * world.max_speed / s, vy * world.max_speed / s
                cmds[r.name] = (vx, vy)
            rig.set_velocities(cmds)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "configs/virtual-rig.toml")
