"""The settings every training method shares (seed, wind, contract, actor width, autopilot gains) and the
run record a model file carries; each algorithm's settings class extends RunSettings with its own."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from supervisor.learning.wind import WindSpec
from supervisor.policy import Contract


@dataclass
class RunSettings:
    """The contract, the actor, the gains and the wind of a training run (a subclass adds its own settings,
    checks them with ``_problems()`` and raises).

    :param seed: seeds the run (initial weights, noise, episodes or paths, the simulator)
    :param wind: wind spec (see supervisor.learning.wind), e.g. "5@90", "0-7@0-360" or "0"
    :param bounding_box_m: box edge (m): the contract's box and the longest leg
    :param scaling_factor: action scale: setpoint offset = box * scaling_factor * a
    :param steps_u: physics steps per action (dt = 0.01 s)
    :param net_width: hidden width of the actor, two tanh layers (paper: 128)
    :param params: ArduPilot-named autopilot parameters overriding the simulator defaults
    :param airframe: the airframe file trained for (sim_bridge/airframes/*.yaml); None: the Tarot T-18
    :param contract_version: the observation contract the policy is trained on (1: the paper's 12 values; 2: plus
        the leg frame, the next leg's preview and the previous action, DESIGN.md section 2)
    """

    seed: int = 0
    wind: str = "0"
    bounding_box_m: float = 20.0
    scaling_factor: float = 0.12
    steps_u: int = 31
    net_width: int = 128
    params: dict[str, float] = field(default_factory=dict)
    airframe: str | None = None
    contract_version: int = 1

    def _problems(self) -> list[str]:
        """What is wrong with the shared settings."""
        problems = [f"{name}={getattr(self, name)!r} (expected >= 1)" for name in ("steps_u", "net_width")
                    if int(getattr(self, name)) < 1]
        from supervisor.observation import CONTRACT_VERSIONS

        if self.contract_version not in CONTRACT_VERSIONS or isinstance(self.contract_version, bool):
            problems.append(f"contract_version={self.contract_version!r} (expected one of "
                            f"{', '.join(map(str, CONTRACT_VERSIONS))})")
        if int(self.seed) < 0:  # numpy's and SB3's seeding take none
            problems.append(f"seed={self.seed!r} (expected >= 0)")
        if self.airframe is not None:
            from sim_bridge.airframe import load_airframe

            try:
                load_airframe(self.airframe)
            except ValueError as exc:
                problems.append(f"airframe: {exc}")
        return problems

    def airframe_record(self) -> dict[str, Any]:
        """The airframe a model is trained for, as its file records it: the file (None: the built-in T-18)
        and every field."""
        from sim_bridge.airframe import resolve_airframe

        fields = resolve_airframe(self.airframe)
        return {"file": self.airframe, **{k: list(v) if isinstance(v, tuple) else v for k, v in fields.items()}}

    def wind_spec(self) -> WindSpec:
        return WindSpec.parse(self.wind)  # raises on a bad spec

    def angle_max_rad(self) -> float:
        """The autopilot's ANGLE_MAX flown, rad: the gains', else the simulator's default."""
        from sim_bridge.params import default_params
        from supervisor.authority import angle_max_rad

        return angle_max_rad({**default_params(), **self.params}["ANGLE_MAX"])

    def contract(self) -> Contract:
        """The contract trained on; from v2 on, its lean bounds cover the autopilot's ANGLE_MAX
        (supervisor.observation.default_observation_bounds)."""
        from supervisor.observation import default_observation_bounds

        low, high = default_observation_bounds(self.bounding_box_m, self.contract_version, self.angle_max_rad())
        return Contract(bounding_box_m=self.bounding_box_m, scaling_factor=self.scaling_factor, steps_u=self.steps_u,
                        version=self.contract_version, obs_low=tuple(low), obs_high=tuple(high))


def run_metadata(settings: RunSettings, gains: dict[str, float], command: str, *, algorithm: str | None = None,
                 **run: Any) -> dict[str, Any]:
    """What a model file records (`supervisor export` carries it into the policy): the algorithm (evolve and
    td3 name theirs; train's files name none), the settings, the contract, the autopilot gains it flew, the wind,
    the command and seed, and ``run``'s figures (wall time, steps, histories)."""
    head = {} if algorithm is None else {"algorithm": algorithm}
    return {**head, "settings": asdict(settings), "contract": settings.contract().to_dict(),
            "gains": {k: float(v) for k, v in gains.items()}, "airframe": settings.airframe_record(),
            "wind": settings.wind_spec().to_dict(),
            "command": command, "seed": settings.seed, **run}
