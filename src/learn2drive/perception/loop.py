"""Closed loop: a learned bundle drives the simulated car (``learn2drive sim --driver BUNDLE``).

Every 10 ms the simulated world (:class:`learn2drive.sim.LiveSim`) records a sample and hands its
messages (wheel speed, speed limit, pose, IMU, and the laser scans completed since the last sample)
to :meth:`Perception.step <learn2drive.perception.run.Perception.step>`, exactly as a log's
messages go through ``learn2drive run``; the command of the chosen system then sets the car's speed
for the next 10 ms, within the speed controller's +0.02 / -0.09 mph per step (the limits of
:class:`learn2drive.speed.Vehicle`). So the system is judged on what the car feels with its own
commands, not on a replay of someone else's drive.

Systems (:data:`SYSTEMS`): ``limits`` (the speed limit at the car, the thesis's baseline; no
bundle needed), ``reactive`` (the bundle's planner on the causal shock, thesis ch. 2) and
``proactive`` (the limit capped before the ground the terrain classifier scores above its
threshold, to the planner's speed for the shock predicted there, ch. 3: the prediction, not the
shock felt, triggers the slow-down; :mod:`learn2drive.perception.proactive`; needs the terrain
part). The car knows the limit where it is, not ahead, so after a limit drops it brakes from the
sign as hard as the controller allows. Lasers are cast only for ``proactive`` (the others never
read them; leaving them out changes nothing else of the drive).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Iterator, Sequence

import numpy as np

from learn2drive.errors import ParameterError
from learn2drive.io import MPH, Drive, G
from learn2drive.perception.run import Output, Perception
from learn2drive.progress import Progress, silent

#: The systems that can drive, and the output topic each takes its command from.
SYSTEMS: dict[str, str | None] = {
    "limits": None,
    "reactive": "/perception/speed/reactive",
    "proactive": "/perception/speed/proactive",
}


class ClosedLoop:
    """One closed-loop drive of ``miles`` of ``route`` (seed ``seed``) by ``system``.

    ``perception`` is a loaded :class:`~learn2drive.perception.run.Perception` (None only for
    ``limits``); ``lasers`` the count or :class:`~learn2drive.sim.LaserConfig` s of the world (for
    ``proactive``: as the bundle's terrain part learned from); ``pose_error`` as for
    :func:`~learn2drive.sim.simulate`. Iterate :meth:`outputs` to drive (every perception output, in
    the order made); then :meth:`drive` is the recorded drive and :attr:`commands` the command of
    every sample (NaN at the last, which ends the route)."""

    def __init__(
        self,
        perception: Perception | None,
        route: str = "mountain",
        miles: float = 1.0,
        seed: int = 1,
        *,
        system: str = "proactive",
        lasers: int | Sequence = 1,
        pose_error=None,
    ):
        from learn2drive.sim import LiveSim

        if system not in SYSTEMS:
            raise ParameterError(f"unknown system {system!r}; choices: {', '.join(SYSTEMS)}")
        if system != "limits":
            if perception is None:
                raise ParameterError(f"the {system} system needs a bundle")
            if "speed" not in perception.bundle.parts:
                why = perception.bundle.skipped.get("speed", "not learned")
                raise ParameterError(f"the bundle has no speed part ({why}): nothing to drive with")
        if system == "proactive" and "terrain" not in perception.bundle.parts:
            why = perception.bundle.skipped.get("terrain", "not learned")
            raise ParameterError(
                f"the bundle has no terrain part ({why}): the proactive system needs it "
                "(--system reactive drives with the speed part alone)"
            )
        self.system = system
        self.perception = perception if system != "limits" else None
        self.world = LiveSim(
            route,
            miles,
            seed,
            lasers=lasers if system == "proactive" else 0,
            pose_error=pose_error,
        )
        self.topic = SYSTEMS[system]
        self.commands: np.ndarray | None = None
        self.wall_s = 0.0
        self.skipped: dict[str, str] = {}

    def outputs(self, progress: Progress = silent) -> Iterator[Output]:
        """Drive to the end of the route, yielding every perception output as it is made."""
        world, perception = self.world, self.perception
        if perception is not None:
            self.skipped = perception.bind(world.skeleton())
            needs = "speed" if self.system == "reactive" else "proactive"
            if needs in self.skipped:
                raise ParameterError(f"{self.system}: {needs} skipped: {self.skipped[needs]}")
        length = world.world.length
        commands: list[float] = []
        command = math.nan
        next_report = 0.0
        start = time.perf_counter()
        while True:
            messages = world.sense()
            for t, stream, msg in messages:
                if perception is None:
                    if stream == "speed_limit":
                        command = float(msg["speed_limit"])
                    continue
                for out in perception.step(stream, t, msg):
                    if out.topic == self.topic:
                        command = float(out.value)
                    yield out
            if world.finished:
                commands.append(math.nan)
                break
            commands.append(command)
            world.advance(command)
            if world.t >= next_report:
                next_report = world.t + 1.0
                progress(int(min(world.distance, length)), int(length), self.system)
        progress(int(length), int(length), self.system)
        self.wall_s = time.perf_counter() - start
        self.commands = np.asarray(commands)

    def run(self, progress: Progress = silent) -> ClosedLoop:
        """Drive to the end, keeping no outputs; returns self."""
        for _ in self.outputs(progress):
            pass
        return self

    def drive(self) -> Drive:
        return self.world.drive()


@dataclasses.dataclass
class LoopScore:
    """What the car felt on one closed-loop drive: completion time, L4 shock (sum of (shock / G)^4
    x metres driven, so that drives at different speeds compare) and the ISO 2631-1 VDV of the
    shock the speed part's filter extracts from the recorded IMU, the distance, the mean speed, the
    largest excess over the limit (while braking after a limit drop) and the fraction of the drive
    where the command was under the limit."""

    route: str
    seed: int
    system: str
    time_s: float
    l4: float
    vdv: float
    distance_m: float
    mean_speed_mph: float
    max_over_limit_mph: float
    below_limit_fraction: float
    wall_s: float

    @classmethod
    def of(
        cls, loop: ClosedLoop, drive: Drive, route: str, seed: int, preset: str = "thesis"
    ) -> LoopScore:
        from learn2drive.shock import BandClippedWarning, extract_shock, vdv

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BandClippedWarning)
            series = extract_shock(drive, preset=preset, speed="wheel_speed")
        shock = np.nan_to_num(series.shock)
        l4 = float(np.sum((shock[:-1] / G) ** 4 * np.diff(series.distance)))
        truth = drive.meta["truth"]
        limit = drive["speed_limit"]["speed_limit"]
        cmd = loop.commands
        ok = np.isfinite(cmd)
        return cls(
            route,
            int(seed),
            loop.system,
            float(truth.t[-1] - truth.t[0]),
            l4,
            float(vdv(shock, series.fs)),
            float(truth.distance[-1]),
            float(truth.distance[-1] / (truth.t[-1] - truth.t[0]) / MPH),
            float(max(np.max(truth.speed - limit), 0.0) / MPH),
            float(np.mean(cmd[ok] < limit[ok] * (1 - 1e-9))) if ok.any() else 0.0,
            loop.wall_s,
        )


def drive_and_score(
    perception: Perception | None,
    route: str,
    miles: float,
    seed: int,
    system: str,
    *,
    lasers=1,
    preset: str = "thesis",
    progress: Progress = silent,
) -> LoopScore:
    """One closed-loop drive by ``system`` and its :class:`LoopScore`."""
    loop = ClosedLoop(perception, route, miles, seed, system=system, lasers=lasers).run(progress)
    return LoopScore.of(loop, loop.drive(), route, seed, preset)


__all__ = ["SYSTEMS", "ClosedLoop", "LoopScore", "drive_and_score"]
