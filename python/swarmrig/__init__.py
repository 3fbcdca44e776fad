"""Write swarm controllers in Python for a swarmrig server.

The same script runs against every world a server can run — a simulation
(``swarmrig run --sim``), the closed-loop virtual rig, a dry-run replay of
footage, the live lab — because the script only ever talks to the server::

    import swarmrig

    rig = swarmrig.connect("configs/virtual-rig.toml")
    while rig.running():
        world = rig.step()                    # waits for the next tick
        cmds = {}
        for r in world.robots:                # the robots this controller drives
            goal = world.goal(r.team)
            cmds[r.name] = my_controller(r, world.neighbours(r), goal)   # (vx, vy), m/s
        rig.set_velocities(cmds)

The server waits for the answer until the tick's deadline
(``world.deadline``); a late answer leaves the robots it drives stopped
(``controller-late``) for that tick. Velocities pass every safety check the
server applies to its own controllers; non-finite values, unknown names and
excess speed or acceleration are refused or clamped and counted in the
session's summary. See ``docs/controllers-python.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import TracebackType

import zenoh

from ._endpoint import ConfigError, Endpoint, check_private, from_config, socket_dir, zenoh_config

__all__ = ["ConfigError", "Rig", "Robot", "Team", "World", "connect", "socket_dir"]


@dataclass(frozen=True)
class Robot:
    """One robot in one tick, as the server tracked it."""

    index: int
    name: str
    team: str
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    #: Seen in the newest camera frame.
    seen: bool
    #: Free to move this tick (not lost, not held by e-stop, pause or start-up).
    active: bool
    #: Its place in its team's formation at the goal.
    target: tuple[float, float]
    #: The velocity the server passed on for it last tick, after its clamps and
    #: safety checks (zero when stopped): where this tick's acceleration limit
    #: starts. Zero for robots this controller does not drive.
    commanded: tuple[float, float]
    #: Driven by this controller (otherwise by a built-in one).
    driven: bool
    neighbour_indices: tuple[int, ...] = field(repr=False)

    @property
    def position(self) -> tuple[float, float]:
        return (self.x, self.y)

    @property
    def velocity(self) -> tuple[float, float]:
        return (self.vx, self.vy)


@dataclass(frozen=True)
class Team:
    name: str
    goal: tuple[float, float]
    goal_radius: float
    #: Driven by this controller.
    external: bool


@dataclass(frozen=True)
class World:
    """One control tick's world."""

    tick: int
    #: Seconds since the session's start.
    t: float
    #: Seconds since the previous tick.
    dt: float
    #: How long the server waits for this tick's answer, seconds.
    deadline: float
    sensing_radius: float
    max_speed: float
    max_accel: float
    #: ``(width, height, margin)``, metres.
    arena: tuple[float, float, float]
    teams: tuple[Team, ...]
    #: Every robot, in configuration order.
    all_robots: tuple[Robot, ...]
    #: Whether the server waits for an answer (some robot it drives may move).
    wait: bool
    #: The session has ended: nothing more will come.
    ended: bool
    session: int = field(repr=False, default=0)

    @property
    def robots(self) -> list[Robot]:
        """The robots this controller drives."""
        return [r for r in self.all_robots if r.driven]

    def robot(self, name: str) -> Robot:
        for r in self.all_robots:
            if r.name == name:
                return r
        raise KeyError(name)

    def goal(self, team: str) -> tuple[float, float]:
        """The team's goal ``(x, y)``."""
        for t in self.teams:
            if t.name == team:
                return t.goal
        raise KeyError(team)

    def team(self, name: str) -> Team:
        for t in self.teams:
            if t.name == name:
                return t
        raise KeyError(name)

    def neighbours(self, r: Robot) -> list[Robot]:
        """What robot ``r`` senses: the robots within the sensing radius
        (eq. 4.9 of the dissertation), nearest first."""
        return [self.all_robots[j] for j in r.neighbour_indices]

    @staticmethod
    def parse(body: bytes) -> World:
        m = json.loads(body)
        robots = tuple(
            Robot(
                index=i,
                name=r["name"],
                team=r["team"],
                x=r["x"],
                y=r["y"],
                theta=r["theta"],
                vx=r["vx"],
                vy=r["vy"],
                seen=r["seen"],
                active=r["active"],
                target=(r["target"][0], r["target"][1]),
                commanded=(r["commanded"][0], r["commanded"][1]),
                driven=r["driven"],
                neighbour_indices=tuple(r["neighbours"]),
            )
            for i, r in enumerate(m["robots"])
        )
        teams = tuple(
            Team(t["name"], (t["goal"][0], t["goal"][1]), t["goal_radius"], t["external"]) for t in m["teams"]
        )
        return World(
            tick=m["tick"],
            t=m["t"],
            dt=m["dt"],
            deadline=m["deadline"],
            sensing_radius=m["sensing_radius"],
            max_speed=m["max_speed"],
            max_accel=m["max_accel"],
            arena=(m["arena"][0], m["arena"][1], m["arena"][2]),
            teams=teams,
            all_robots=robots,
            wait=m["wait"],
            ended=m["ended"],
            session=m["session"],
        )


def _finite_or_none(v: float) -> float | None:
    # JSON has no NaN: a non-finite value travels as null, which the server
    # refuses (and counts) for that robot, holding it stopped.
    f = float(v)
    return f if math.isfinite(f) else None


class Rig:
    """A connection to a running swarmrig session (see :func:`connect`)."""

    def __init__(self, endpoint: Endpoint, session: zenoh.Session, silence: float) -> None:
        self._endpoint = endpoint
        self._session = session
        self._silence = silence
        self._cond = threading.Condition()
        self._newest: bytes | None = None
        self._last: World | None = None
        self._ended = False
        self._closed = False
        self._answered: tuple[int, int] | None = None
        self._sub = session.declare_subscriber(endpoint.world_key, self._on_world)
        self._pub = session.declare_publisher(endpoint.answer_key)

    def _on_world(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self._newest = sample.payload.to_bytes()
            self._cond.notify_all()

    @property
    def lab(self) -> str:
        return self._endpoint.lab

    def running(self) -> bool:
        """False once the session has said it ended (or fell silent)."""
        return not self._ended

    def step(self, timeout: float | None = None) -> World:
        """Wait for the next tick's world and return it (the newest, when
        several came while the controller was busy).

        When the session ends, or nothing comes for the ``silence`` given
        to :func:`connect`, the world returned has ``ended`` set and
        :meth:`running` turns false. With ``timeout`` (seconds), waiting
        longer than that raises :class:`TimeoutError` and the session goes on."""
        limit = self._silence if timeout is None else timeout
        due = time.monotonic() + limit
        with self._cond:
            while self._newest is None:
                left = due - time.monotonic()
                if self._ended:
                    return self._final()
                if left <= 0:
                    if timeout is not None:
                        raise TimeoutError(f"no world from lab `{self.lab}` within {timeout} s")
                    self._ended = True
                    return self._final()
                self._cond.wait(left)
            body, self._newest = self._newest, None
        world = World.parse(body)
        self._last = world
        if world.ended:
            self._ended = True
        return world

    def _final(self) -> World:
        """The end as the script sees it: the last world (an empty one, if
        none came), not waited for, ended."""
        if self._last is None:
            return World(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), (), (), False, True)
        return dataclasses.replace(self._last, wait=False, ended=True)

    def set_velocities(self, cmds: Mapping[str, tuple[float, float]]) -> None:
        """Answer the last world: ``{robot name: (vx, vy)}`` in m/s. Robots
        left out are held stopped for the tick. Only the first answer to a
        world counts: a second one is not sent. Nothing is sent for a world
        the server does not wait on, nor after the end."""
        w = self._last
        if w is None or w.ended or not w.wait or self._answered == (w.session, w.tick):
            return
        body = {
            "session": w.session,
            "tick": w.tick,
            "velocities": {name: [_finite_or_none(v[0]), _finite_or_none(v[1])] for name, v in cmds.items()},
        }
        self._answered = (w.session, w.tick)
        self._pub.put(json.dumps(body, allow_nan=False))

    def close(self) -> None:
        """Leave the session (again: nothing)."""
        if self._closed:
            return
        self._closed = True
        self._session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> Rig:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def connect(config: str | os.PathLike[str], *, wait: float = 30.0, silence: float = 10.0) -> Rig:
    """Connect to the server running the lab file ``config`` (as in
    ``swarmrig run --config FILE``), found from ``lab.name`` and
    ``controller.external.endpoint``. Retries for up to ``wait`` seconds while
    the server is not up yet; :meth:`Rig.step` reports the end of the session
    after ``silence`` seconds without a world."""
    endpoint = from_config(config)
    zenoh_config(endpoint)  # missing keys are the user's to fix now, not to retry
    last_error: Exception | None = None
    due = time.monotonic() + wait
    while True:
        # Checked before every attempt: the directory may appear meanwhile,
        # and must then be the server user's own.
        if endpoint.private_dir is None or check_private(endpoint.private_dir):
            try:
                session = zenoh.open(zenoh_config(endpoint))
            except Exception as e:  # zenoh raises ZError when nothing listens yet
                last_error = e
            else:
                try:
                    return Rig(endpoint, session, silence)
                except BaseException:
                    session.close()  # type: ignore[no-untyped-call]
                    raise
        if time.monotonic() >= due:
            raise ConnectionError(f"no swarmrig session of lab `{endpoint.lab}` at {endpoint.locator}: {last_error}")
        time.sleep(0.05)
