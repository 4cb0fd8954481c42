"""Scenario: everything one run needs, as one frozen, validated pydantic model.

A scenario has these sections (the same names as the TOML file sections):

``team``        number of agents, vehicle (preset or custom, optionally one per agent), initial states
``graph``       interaction graph (ring, line, star, complete, grid, random geometric, explicit edges)
``leaders``     0-based ids of the agents that know the reference r(t)
``formation``   offsets d_i0 (explicit or a shape)
``reference``   reference formation trajectory r(t) (``kind`` plus that kind's fields)
``controller``  control law (exact, small-angle, cascaded) and gains
``observer``    extended observer gains, measured outputs, discretization
``feedforward`` feedforward mode, saturation bounds (33)-(34), T_convergence
``sensors``     measurement noise, neighbour-velocity measurement
``sim``         duration, physics step, control period, recording, seed, divergence limit

:meth:`Scenario.build` turns the model into the plain objects the simulator uses.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .control.base import CascadedGains, FlatnessGains
from .errors import FlatformError, ScenarioError
from .graph import Topology
from .reference import Reference, reference_from_dict
from .vehicle import QuadrotorParams

__all__ = [
    "Scenario",
    "BuiltScenario",
    "VehicleModel",
    "InitialModel",
    "TeamModel",
    "GraphModel",
    "FormationModel",
    "ReferenceModel",
    "GainsModel",
    "CascadedModel",
    "ControllerModel",
    "ObserverModel",
    "FeedforwardModel",
    "SensorModel",
    "SimModel",
]


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=True)


def _finite(v: float, name: str) -> float:
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


class VehicleModel(_Model):
    """Vehicle parameters: a preset, optionally with fields overridden."""

    preset: str | None = "ardrone2"
    mass: float | None = None
    inertia: tuple[float, float, float] | None = None
    gravity: float | None = None
    arm_length: float | None = None
    thrust_max: float | None = None
    thrust_min: float | None = None
    torque_max: tuple[float, float, float] | None = None
    unlimited: bool = False  # drop the actuator limits of the preset

    def build(self) -> QuadrotorParams:
        if self.preset is not None:
            base = QuadrotorParams.preset(self.preset).to_dict()
        else:
            if self.mass is None or self.inertia is None:
                raise ValueError("a custom vehicle (preset unset) needs at least mass and inertia")
            base = {"name": "custom"}
        for f in ("mass", "inertia", "gravity", "arm_length", "thrust_max", "thrust_min", "torque_max"):
            v = getattr(self, f)
            if v is not None:
                base[f] = v
        if self.unlimited:
            base["thrust_max"] = None
            base["torque_max"] = None
        return QuadrotorParams(**base)


class InitialModel(_Model):
    """Initial states.

    ``mode = "formation"``: agent i starts level and at rest at r(0) + d_i0 + an error
    (``position_error`` per agent, plus Gaussian ``position_error_std`` drawn with the run's
    seed). ``mode = "explicit"``: ``positions`` per agent.
    """

    mode: Literal["formation", "explicit"] = "formation"
    positions: list[tuple[float, float, float]] | None = None
    position_error: list[tuple[float, float, float]] | None = None
    position_error_std: float = 0.0
    yaw: float = 0.0

    @field_validator("position_error_std")
    @classmethod
    def _std(cls, v: float) -> float:
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"must be finite and >= 0, got {v}")
        return v


class TeamModel(_Model):
    n_agents: int = Field(4, ge=1)
    vehicle: VehicleModel = VehicleModel()
    vehicles: list[VehicleModel] | None = None
    initial: InitialModel = InitialModel()


class GraphModel(_Model):
    kind: Literal["paper-ring", "ring", "line", "star", "complete", "grid", "random-geometric", "edges"] = "ring"
    edges: list[tuple[int, int]] | None = None
    rows: int | None = None
    cols: int | None = None
    mean_degree: float = 6.0
    seed: int = 0


class FormationModel(_Model):
    """Offsets d_i0 (m) of every agent from the reference (eq. 28)."""

    shape: Literal["paper", "explicit", "polygon", "line", "v", "grid"] = "paper"
    offsets: list[tuple[float, ...]] | None = None
    scale: float = 1.0  # polygon radius, line/v/grid spacing, m
    rotation_deg: float = 0.0
    angle_deg: float = 30.0  # V half-angle
    rows: int | None = None
    altitude: list[float] | None = None  # per-agent Z offsets, m


class ReferenceModel(_Model):
    """``kind`` and the fields of that reference class (see :mod:`flatform.reference`)."""

    model_config = ConfigDict(frozen=True, extra="allow", allow_inf_nan=True)
    kind: str = "circle"


class GainsModel(_Model):
    """Flatness gains: a named set or explicit values (k1 first)."""

    preset: Literal["paper", "paper-swapped", "bandwidth", "explicit"] = "paper"
    bandwidth: float | None = None  # rad/s, with preset = "bandwidth"
    bandwidth_z: float | None = None
    bandwidth_psi: float | None = None
    kx: tuple[float, float, float, float] | None = None
    ky: tuple[float, float, float, float] | None = None
    kz: tuple[float, float] | None = None
    kpsi: tuple[float, float] | None = None

    def build(self) -> FlatnessGains:
        if self.preset == "paper":
            base = FlatnessGains.paper()
        elif self.preset == "paper-swapped":
            base = FlatnessGains.paper_swapped()
        elif self.preset == "bandwidth":
            if self.bandwidth is None:
                raise ValueError("preset = 'bandwidth' needs controller.gains.bandwidth (rad/s)")
            base = FlatnessGains.from_bandwidth(self.bandwidth, self.bandwidth_z, self.bandwidth_psi)
        else:
            base = FlatnessGains.paper()
            if self.kx is None:
                raise ValueError("preset = 'explicit' needs at least kx")
        d = base.to_dict()
        for k in ("kx", "ky", "kz", "kpsi"):
            v = getattr(self, k)
            if v is not None:
                d[k] = list(v)
        if self.preset == "explicit" and self.ky is None:
            d["ky"] = d["kx"]
        return FlatnessGains(**{k: tuple(v) for k, v in d.items()})


class CascadedModel(_Model):
    kp: float = 1.5
    kd: float = 0.1
    kz: tuple[float, float] = (2.2, 3.1)
    kp_att: tuple[float, float, float] = (36.0, 36.0, 10.2)
    kd_att: tuple[float, float, float] = (12.0, 12.0, 17.3)
    max_tilt_deg: float = 35.0
    use_feedforward: bool = False

    def build(self) -> CascadedGains:
        return CascadedGains(kp=self.kp, kd=self.kd, kz=self.kz, kp_att=self.kp_att, kd_att=self.kd_att, max_tilt_deg=self.max_tilt_deg)


class ControllerModel(_Model):
    law: Literal["exact", "small-angle", "cascaded"] = "exact"
    gains: GainsModel = GainsModel()
    cascaded: CascadedModel = CascadedModel()


class ObserverModel(_Model):
    """Extended observer (20): gains, measured outputs, discretization, initial estimate."""

    gains: Literal["paper", "bandwidth", "poles", "explicit"] = "paper"
    bandwidth: float | None = None
    poles: list[tuple[float, float]] | None = None  # [re, im] pairs, rad/s
    L: list[list[float]] | None = None  # 5 rows x m columns
    measured: Literal["position", "position-velocity"] = "position-velocity"
    discretization: Literal["euler", "zoh"] = "euler"
    init: Literal["zero", "measurement"] = "measurement"


class FeedforwardModel(_Model):
    """Feedforward of the guidance vector's derivatives (sec. 4.2).

    ``bounds`` are (b1, b2, b3, b4) of eq. (33) on the 1st..4th derivatives; ``inf`` is no
    bound. They apply while t <= ``t_convergence`` (eq. 34).
    """

    mode: Literal["none", "observer", "observer-saturated", "ideal"] = "observer-saturated"
    bounds: tuple[float, float, float, float] = (math.inf, 3.5e-3, 3.5e-4, 3.5e-5)
    t_convergence: float = 5.0

    @field_validator("bounds")
    @classmethod
    def _bounds(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        for k, b in enumerate(v):
            if math.isnan(b) or b < 0:
                raise ValueError(f"bounds[{k}] = {b} must be >= 0 (inf for no bound)")
        return v


class SensorModel(_Model):
    position_noise_std: float = 0.0  # m
    velocity_noise_std: float = 0.0  # m/s
    angle_noise_std: float = 0.0  # rad
    rate_noise_std: float = 0.0  # rad/s
    neighbor_velocity: bool = True  # neighbours' velocities are measured (paper sec. 5)

    @model_validator(mode="after")
    def _nonneg(self) -> "SensorModel":
        for f in ("position_noise_std", "velocity_noise_std", "angle_noise_std", "rate_noise_std"):
            v = getattr(self, f)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{f} = {v} must be finite and >= 0")
        return self


class SimModel(_Model):
    duration: float = 100.0  # s
    dt_physics: float = 0.001  # s
    control_period: float = 0.02  # s
    record_every: int = Field(1, ge=1)  # in control periods
    record_estimates: bool = True
    seed: int = 0
    tilt_limit_deg: float = 80.0
    backend: Literal["numba", "numpy"] = "numba"
    parallel: Literal["auto", "on", "off"] = "auto"
    settle_time: float = 20.0  # s, metrics "after settling" start here

    @model_validator(mode="after")
    def _timing(self) -> "SimModel":
        for f in ("duration", "dt_physics", "control_period"):
            v = getattr(self, f)
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f"{f} = {v} must be a finite number > 0 (seconds)")
        ratio = self.control_period / self.dt_physics
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(
                f"control_period = {self.control_period} s is not a whole multiple of dt_physics = "
                f"{self.dt_physics} s (ratio {ratio:.6g}); choose e.g. control_period = "
                f"{max(1, round(ratio)) * self.dt_physics:g}"
            )
        if not 0 < self.tilt_limit_deg < 90:
            raise ValueError(f"tilt_limit_deg = {self.tilt_limit_deg} must be in (0, 90)")
        if not math.isfinite(self.settle_time) or self.settle_time < 0:
            raise ValueError(f"settle_time = {self.settle_time} must be finite and >= 0")
        return self

    @property
    def n_sub(self) -> int:
        return int(round(self.control_period / self.dt_physics))

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.control_period))


class Scenario(_Model):
    """Everything one run needs (frozen). Presets are named Scenarios (:mod:`flatform.presets`)."""

    name: str = "custom"
    description: str = ""
    faithful: bool = False  # uses only the paper's printed numbers
    team: TeamModel = TeamModel()
    graph: GraphModel = GraphModel()
    leaders: list[int] = [0]
    formation: FormationModel = FormationModel()
    reference: ReferenceModel = ReferenceModel(kind="circle", radius=3.0, omega=0.1, paper_convention=True)
    controller: ControllerModel = ControllerModel()
    observer: ObserverModel = ObserverModel()
    feedforward: FeedforwardModel = FeedforwardModel()
    sensors: SensorModel = SensorModel()
    sim: SimModel = SimModel()

    def build(self) -> "BuiltScenario":
        """Plain objects for the simulator. Raises ScenarioError naming the field on bad input."""
        return build_scenario(self)

    def with_overrides(self, overrides: dict[str, Any]) -> "Scenario":
        """A copy with dotted-path fields replaced, e.g. ``{"controller.gains.bandwidth": 2.0}``."""
        data = self.model_dump(mode="python")
        for path, value in overrides.items():
            node = data
            keys = path.split(".")
            for key in keys[:-1]:
                if not isinstance(node, dict) or key not in node:
                    raise ScenarioError(f"--set {path}: {key!r} is not a section of the scenario")
                if node[key] is None:
                    node[key] = {}
                node = node[key]
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {path}: cannot set a field inside a value")
            node[keys[-1]] = value
        return type(self).model_validate(data)


@dataclasses.dataclass(frozen=True)
class BuiltScenario:
    """The simulator's view of a scenario (plain objects and arrays)."""

    scenario: Scenario
    topology: Topology
    offsets: np.ndarray  # (n, 3) d_i0, m
    reference: Reference
    vehicles: tuple[QuadrotorParams, ...]
    x0: np.ndarray  # (n, 12)
    n_agents: int


def _formation_offsets(f: FormationModel, n: int) -> np.ndarray:
    from . import formation as fm

    if f.shape == "paper":
        if n != 4:
            raise ValueError(f"shape = 'paper' has 4 offsets (sec. 5.3) but team.n_agents = {n}; use 'polygon'")
        off2 = fm.paper_offsets() * f.scale
    elif f.shape == "explicit":
        if f.offsets is None:
            raise ValueError("shape = 'explicit' needs formation.offsets, one [dx, dy] or [dx, dy, dz] per agent")
        if len(f.offsets) != n:
            raise ValueError(f"formation.offsets has {len(f.offsets)} entries but team.n_agents = {n}")
        off2 = np.array([list(o) + [0.0] * (3 - len(o)) for o in f.offsets], dtype=float)
        for i, o in enumerate(f.offsets):
            if len(o) not in (2, 3):
                raise ValueError(f"formation.offsets[{i}] = {list(o)} must have 2 or 3 entries (m)")
            if not all(math.isfinite(v) for v in o):
                raise ValueError(f"formation.offsets[{i}] = {list(o)} must be finite")
    elif f.shape == "polygon":
        off2 = fm.regular_polygon_offsets(n, f.scale, math.radians(f.rotation_deg))
    elif f.shape == "line":
        off2 = fm.line_offsets(n, f.scale)
    elif f.shape == "v":
        off2 = fm.v_offsets(n, f.scale, f.angle_deg)
    else:
        rows = f.rows or int(math.floor(math.sqrt(n)))
        if n % rows:
            raise ValueError(f"grid formation: n_agents = {n} is not divisible by rows = {rows}")
        off2 = fm.grid_offsets(rows, n // rows, f.scale)
    off = np.zeros((n, 3))
    off[:, : off2.shape[1]] = off2[:, :3]
    if f.shape not in ("paper", "explicit", "polygon") and f.rotation_deg:
        c, s = math.cos(math.radians(f.rotation_deg)), math.sin(math.radians(f.rotation_deg))
        off[:, :2] = off[:, :2] @ np.array([[c, s], [-s, c]])
    if f.altitude is not None:
        if len(f.altitude) != n:
            raise ValueError(f"formation.altitude has {len(f.altitude)} entries but team.n_agents = {n}")
        off[:, 2] = f.altitude
    return off


def _topology(gm: GraphModel, n: int, leaders: list[int]) -> Topology:
    if gm.kind == "paper-ring":
        if n != 4:
            raise ValueError(f"graph.kind = 'paper-ring' has 4 agents but team.n_agents = {n}; use 'ring'")
        return Topology(4, [(0, 1), (1, 2), (2, 3), (3, 0)], leaders)
    if gm.kind == "ring":
        return Topology.ring(n, leaders)
    if gm.kind == "line":
        return Topology.line(n, leaders)
    if gm.kind == "star":
        return Topology.star(n, leaders)
    if gm.kind == "complete":
        return Topology.complete(n, leaders)
    if gm.kind == "grid":
        rows = gm.rows or int(math.floor(math.sqrt(n)))
        cols = gm.cols or n // rows
        if rows * cols != n:
            raise ValueError(f"graph grid {rows} x {cols} does not have team.n_agents = {n} agents")
        return Topology.grid(rows, cols, leaders)
    if gm.kind == "random-geometric":
        return Topology.random_geometric(n, mean_degree=gm.mean_degree, seed=gm.seed, leaders=leaders)
    if gm.edges is None:
        raise ValueError("graph.kind = 'edges' needs graph.edges = [[i, j], ...]")
    return Topology(n, [tuple(e) for e in gm.edges], leaders)


def build_scenario(sc: Scenario) -> BuiltScenario:
    n = sc.team.n_agents
    section = "graph"
    try:
        topo = _topology(sc.graph, n, list(sc.leaders))
        section = "formation"
        offsets = _formation_offsets(sc.formation, n)
        section = "reference"
        ref = reference_from_dict(sc.reference.model_dump())
        section = "team.vehicle"
        if sc.team.vehicles is not None:
            if len(sc.team.vehicles) != n:
                raise ValueError(f"team.vehicles has {len(sc.team.vehicles)} entries but team.n_agents = {n}")
            vehicles = tuple(v.build() for v in sc.team.vehicles)
        else:
            v = sc.team.vehicle.build()
            vehicles = (v,) * n
        section = "controller.gains"
        sc.controller.gains.build()
        sc.controller.cascaded.build()
        section = "team.initial"
        x0 = _initial_states(sc, ref, offsets, n)
    except FlatformError as exc:
        raise ScenarioError(f"{section}: {exc}") from None
    except ValueError as exc:
        raise ScenarioError(f"{section}: {exc}") from None
    return BuiltScenario(sc, topo, offsets, ref, vehicles, x0, n)


def _initial_states(sc: Scenario, ref: Reference, offsets: np.ndarray, n: int) -> np.ndarray:
    ini = sc.team.initial
    x0 = np.zeros((n, 12))
    if ini.mode == "explicit":
        if ini.positions is None or len(ini.positions) != n:
            got = None if ini.positions is None else len(ini.positions)
            raise ValueError(f"mode = 'explicit' needs team.initial.positions with {n} entries, got {got}")
        x0[:, :3] = np.asarray(ini.positions, dtype=float)
    else:
        r0 = ref.evaluate(np.array(0.0), order=0)[0, :3]
        x0[:, :3] = r0 + offsets
    if ini.position_error is not None:
        if len(ini.position_error) != n:
            raise ValueError(f"team.initial.position_error has {len(ini.position_error)} entries, need {n}")
        x0[:, :3] += np.asarray(ini.position_error, dtype=float)
    if ini.position_error_std > 0:
        rng = np.random.default_rng([sc.sim.seed, 1])
        x0[:, :3] += rng.normal(0.0, ini.position_error_std, size=(n, 3))
    if not np.all(np.isfinite(x0)):
        raise ValueError("initial positions are not finite")
    x0[:, 8] = ini.yaw
    return x0
