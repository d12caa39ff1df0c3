"""Scenario file format (YAML), validated with pydantic.

A scenario fixes everything a run needs: agents and their local controllers, the graph with
per-edge gain K_ij and wave impedance b_ij, the formation z*_ij, the network model per directed
channel, the CMM's reconstruction policy, the seed and the duration.  ``load_scenario`` returns a
validated :class:`Scenario` or raises :class:`ScenarioError` holding one line per problem, each
naming the field path (``agents[1].control_rate_hz: ...``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError

from rpbc_dist.schemas.hosts import HostPlan
from rpbc_dist.schemas.network import ChannelModel, ChannelOverride

AXES = ("x", "y", "z")
Axis = Literal["x", "y", "z"]


class ScenarioError(Exception):
    """A scenario file is invalid; ``problems`` holds one ``path: reason`` line per problem."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


# --------------------------------------------------------------------------- agents
class LeaderAxis(_Strict):
    """Leader term on one task axis: τ* = K*(λ z* − r) (DESIGN §1.3, paper eq. 24)."""

    ref: float = Field(description="reference z*_i on this axis [m]")
    gain: float = Field(1.0, ge=0.0, description="leader gain K*_i [N s/m]")


class Placement(_Strict):
    """Rigid placement of a fixed-base robot's base in the world frame."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


class _AgentBase(_Strict):
    id: int = Field(ge=0, description="agent id (unique, used in keys and channel names)")
    control_rate_hz: float = Field(gt=0.0, description="local control rate [Hz]")
    eta: float = Field(1.0, gt=0.0, description="cooperative mass η_i (Theorem 4)")
    gamma: float = Field(0.05, ge=0.0, description="cooperative damping γ_i (Theorem 2)")
    coop_axes: list[Axis] | None = Field(
        None, description="task axes shared with neighbours; default: all the agent's axes"
    )
    leader: dict[Axis, LeaderAxis] = Field(
        default_factory=dict, description="leader axes with reference and gain"
    )

    @property
    def axes(self) -> tuple[str, ...]:
        raise NotImplementedError

    @property
    def cooperative_axes(self) -> tuple[str, ...]:
        chosen = self.axes if self.coop_axes is None else tuple(self.coop_axes)
        return tuple(a for a in AXES if a in chosen)


class PointMassAgent(_AgentBase):
    """An l-dimensional point mass m z̈ = u under the r-passive law (DESIGN §1.5)."""

    kind: Literal["point_mass"] = "point_mass"
    dim: int = Field(2, ge=1, le=3, description="number of task axes (x, y, z in order)")
    mass: float = Field(1.0, gt=0.0, description="physical mass m [kg]")
    z0: list[float] = Field(description="initial position [m]")
    v0: list[float] | None = Field(None, description="initial velocity [m/s]; default 0")

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[: self.dim]


class UrdfArmAgent(_AgentBase):
    """A fixed-base manipulator; z = end-effector position in the world frame."""

    kind: Literal["urdf_arm"] = "urdf_arm"
    robot: str = Field(
        "panda", description="example-robot-data name (panda, ur5, xarm7) or a URDF file path"
    )
    ee_frame: str | None = Field(None, description="end-effector frame; default per robot")
    base: Placement = Field(default_factory=Placement)
    q0: list[float] | None = Field(None, description="initial joint positions [rad]")
    kappa: float = Field(0.05, ge=0.0, description="null-space joint damping κ [N m s/rad]")
    joint_limit_gain: float = Field(
        1.0, ge=0.0, description="stiffness of the mid-range joint potential [N m/rad]"
    )
    torque_limit_scale: float = Field(
        1.0, gt=0.0, description="fraction of the model's effort limits used for saturation"
    )

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES


class DiffDriveAgent(_AgentBase):
    """A differential-drive robot (Elisa-3 class) linearised at its hand point."""

    kind: Literal["diff_drive"] = "diff_drive"
    pose0: tuple[float, float, float] = Field(description="initial (x [m], y [m], θ [rad])")
    hand_offset_m: float = Field(0.02, gt=0.0, description="hand-point offset L [m]")
    wheel_separation_m: float = Field(0.0408, gt=0.0)
    wheel_speed_limit: float = Field(0.6, gt=0.0, description="wheel speed limit [m/s]")
    mass: float = Field(0.039, gt=0.0, description="[kg]")
    yaw_inertia: float = Field(1.2187e-5, gt=0.0, description="[kg m²]")
    position_noise_std_m: float = Field(0.0, ge=0.0, description="camera noise σ [m]")
    noise_seed: int | None = Field(None, description="seed of the camera noise stream")

    @property
    def axes(self) -> tuple[str, ...]:
        return ("x", "y")


Agent = Annotated[PointMassAgent | UrdfArmAgent | DiffDriveAgent, Field(discriminator="kind")]
AGENT_KINDS = ("point_mass", "urdf_arm", "diff_drive")


# --------------------------------------------------------------------------- graph, formation
class EdgeParams(_Strict):
    between: tuple[int, int] = Field(description="the two agent ids of the edge")
    K: float | None = Field(None, ge=0.0, description="edge gain K_ij")
    b: float | None = Field(None, gt=0.0, description="wave impedance b_ij")


class Graph(_Strict):
    topology: Literal["explicit", "ring", "complete"] = "explicit"
    edges: list[tuple[int, int]] = Field(default_factory=list, description="explicit edges")
    K: float = Field(1.5, ge=0.0, description="default edge gain K_ij")
    b: float = Field(1.0, gt=0.0, description="default wave impedance b_ij")
    overrides: list[EdgeParams] = Field(default_factory=list, description="per-edge K and b")


class Formation(_Strict):
    """Desired inter-agent offsets z*_ij = −z*_ji (objective z_j − z_i → z*_ij)."""

    kind: Literal["consensus", "circle", "positions", "offsets"] = "consensus"
    axes: list[Axis] = Field(default_factory=lambda: ["x", "y"], description="circle plane")
    radius: float = Field(0.1, ge=0.0, description="circle radius [m]")
    phase: float = Field(0.0, description="angle of the first agent on the circle [rad]")
    positions: dict[int, list[float]] = Field(
        default_factory=dict, description="kind=positions: target position per agent id"
    )
    offsets: dict[str, list[float]] = Field(
        default_factory=dict, description="kind=offsets: z*_ij per directed edge 'i-j'"
    )


class Coupling(_Strict):
    """Edge coupling φ (DESIGN §1.2): quadratic, or the navigation function of Table 1."""

    kind: Literal["quadratic", "navigation"] = "quadratic"
    R_w: float = Field(30.0, gt=0.0, description="navigation function workspace radius R_w")
    epsilon: float = Field(0.0004, gt=0.0, description="navigation function ε")
    alpha: float = Field(35.0, gt=0.0, description="navigation function α")
    tol: float = Field(1e-12, gt=0.0, description="solver tolerance on r^s [m/s]")
    max_iter: int = Field(60, ge=1, description="solver iteration limit")


class Playout(_Strict):
    """Playout buffer of every incoming channel (docs/design.md §1.4b).

    Slot k is played at t_ref + k·T_N + D_play on the receiver's clock; t_ref is learned from
    the smallest observed transit time, D_play is the jitter depth.
    """

    mode: Literal["schedule", "newest"] = Field(
        "schedule",
        description="schedule: play each slot at its playout time, in order; newest: play the "
        "newest received wave at each tick (no buffering; for comparison)",
    )
    depth_s: float | Literal["auto"] = Field(
        "auto",
        description="jitter depth D_play [s]; auto: the channel's delay spread (max − min) "
        "when the network is emulated with bounded delays, else adaptive from 0",
    )
    margin_s: float | None = Field(
        None, ge=0.0, description="slack added to the delay spread [s]; default one period"
    )
    adaptive: bool | None = Field(
        None,
        description="let D_play grow with the observed jitter; default: when the depth is not "
        "known from the scenario",
    )
    max_depth_s: float = Field(2.0, gt=0.0, description="cap of an adaptive D_play [s]")
    drift_ppm: int = Field(
        200, ge=0, le=100_000, description="ageing of old transit samples [µs/s]: the clock "
        "rate difference between hosts the schedule follows"
    )


class Cmm(_Strict):
    """Communication Management Module options (docs/design.md §1.4, §1.4b)."""

    reconstruction: Literal["zero", "hold", "wvm"] = Field(
        "wvm", description="wave used for a slot that did not arrive in time"
    )
    delay_gain: bool = Field(False, description="delay-dependent gain f ≤ √(1 − dT/dt)")
    playout: Playout = Field(default_factory=Playout)
    redundancy: int = Field(
        16, ge=0, le=255, description="R: previous waves carried by each packet"
    )
    credit_j: float = Field(
        0.2,
        ge=0.0,
        description="β: declared passivity bound per directed channel [J]; a receiver never "
        "uses more than the energy arrived plus β (E_used ≤ E_sent + β)",
    )


class Network(_Strict):
    rate_hz: float = Field(100.0, gt=0.0, description="network rate f_N [Hz]")
    emulate: bool = Field(True, description="route packets through the netem router")
    default: ChannelModel = Field(default_factory=ChannelModel)
    channels: dict[str, ChannelOverride] = Field(
        default_factory=dict, description="overrides per directed channel 'src-dst'"
    )


class Scenario(_Strict):
    name: str = "scenario"
    seed: int = 0
    duration_s: float = Field(20.0, gt=0.0)
    lambda_: float = Field(
        1.0, alias="lambda", gt=0.0, description="output gain λ in r = ż + λz [1/s], > 0"
    )
    origin: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="common origin z_o of the outputs r = ż + λ(z − z_o) [m] (default: the "
        "world frame's origin, as in the paper); waves carry r, so z_o scales wave energies",
    )
    network: Network = Field(default_factory=Network)
    cmm: Cmm = Field(default_factory=Cmm)
    coupling: Coupling = Field(default_factory=Coupling)
    graph: Graph = Field(default_factory=Graph)
    formation: Formation = Field(default_factory=Formation)
    agents: list[Agent] = Field(min_length=1)
    hosts: HostPlan | None = Field(None, description="host plan (multi-host launch)")
    _source: Path | None = PrivateAttr(None)

    # ------------------------------------------------------------------ derived quantities
    def agent(self, agent_id: int) -> PointMassAgent | UrdfArmAgent | DiffDriveAgent:
        for a in self.agents:
            if a.id == agent_id:
                return a
        raise KeyError(agent_id)

    @property
    def ids(self) -> list[int]:
        return [a.id for a in self.agents]

    def edges(self) -> list[tuple[int, int]]:
        """Undirected edges (i < j), in a stable order."""
        ids = self.ids
        if self.graph.topology == "ring":
            n = len(ids)
            raw = [(ids[k], ids[(k + 1) % n]) for k in range(n)] if n > 1 else []
        elif self.graph.topology == "complete":
            raw = [(a, b) for k, a in enumerate(ids) for b in ids[k + 1 :]]
        else:
            raw = list(self.graph.edges)
        out: list[tuple[int, int]] = []
        for a, b in raw:
            e = (min(a, b), max(a, b))
            if a != b and e not in out:
                out.append(e)
        return out

    def edge_params(self, i: int, j: int) -> tuple[float, float]:
        """(K_ij, b_ij) for the undirected edge {i, j}."""
        K, b = self.graph.K, self.graph.b
        for o in self.graph.overrides:
            if set(o.between) == {i, j}:
                K = o.K if o.K is not None else K
                b = o.b if o.b is not None else b
        return K, b

    def edge_axes(self, i: int, j: int) -> tuple[str, ...]:
        """Axes an edge couples: the intersection of both agents' cooperative axes."""
        ai, aj = self.agent(i).cooperative_axes, self.agent(j).cooperative_axes
        return tuple(a for a in AXES if a in ai and a in aj)

    def neighbours(self, i: int) -> list[int]:
        return sorted({b if a == i else a for a, b in self.edges() if i in (a, b)})

    def directed_channels(self) -> list[tuple[int, int]]:
        out = []
        for a, b in self.edges():
            out += [(a, b), (b, a)]
        return out

    def channel_model(self, src: int, dst: int) -> ChannelModel:
        model = self.network.default
        override = self.network.channels.get(f"{src}-{dst}")
        return override.apply(model) if override is not None else model

    def formation_target(self, agent_id: int) -> dict[str, float]:
        """Target position c_i per axis (formations defined by positions); {} for offsets."""
        f = self.formation
        if f.kind == "circle":
            k = self.ids.index(agent_id)
            ang = f.phase + 2.0 * math.pi * k / len(self.ids)
            out = {ax: 0.0 for ax in AXES}
            out[f.axes[0]] = f.radius * math.cos(ang)
            if len(f.axes) > 1:
                out[f.axes[1]] = f.radius * math.sin(ang)
            return out
        if f.kind == "positions":
            vals = f.positions.get(agent_id, [])
            return {ax: (vals[n] if n < len(vals) else 0.0) for n, ax in enumerate(AXES)}
        return {ax: 0.0 for ax in AXES}

    def offset(self, i: int, j: int) -> np.ndarray:
        """z*_ij on the edge's axes: objective z_j − z_i → z*_ij."""
        axes = self.edge_axes(i, j)
        f = self.formation
        if f.kind == "offsets":
            if f"{i}-{j}" in f.offsets:
                v = f.offsets[f"{i}-{j}"]
                return np.array([v[n] if n < len(v) else 0.0 for n in range(len(axes))])
            if f"{j}-{i}" in f.offsets:
                v = f.offsets[f"{j}-{i}"]
                return -np.array([v[n] if n < len(v) else 0.0 for n in range(len(axes))])
            return np.zeros(len(axes))
        ci, cj = self.formation_target(i), self.formation_target(j)
        return np.array([cj[a] - ci[a] for a in axes])

    def control_ticks_per_network_tick(self, agent_id: int) -> int:
        return int(round(self.agent(agent_id).control_rate_hz / self.network.rate_hz))


# --------------------------------------------------------------------------- semantic checks
def _semantic_problems(s: Scenario) -> list[str]:
    p: list[str] = []
    ids = s.ids
    seen: dict[int, int] = {}
    for n, a in enumerate(s.agents):
        if a.id in seen:
            p.append(f"agents[{n}].id: duplicate agent id {a.id} (also agents[{seen[a.id]}])")
        seen.setdefault(a.id, n)
        ratio = a.control_rate_hz / s.network.rate_hz
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
            p.append(
                f"agents[{n}].control_rate_hz: {a.control_rate_hz:g} Hz is not an integer "
                f"multiple of network.rate_hz {s.network.rate_hz:g} Hz"
            )
        if a.coop_axes is not None:
            for ax in a.coop_axes:
                if ax not in a.axes:
                    p.append(
                        f"agents[{n}].coop_axes: agent kind {a.kind} has no axis '{ax}' "
                        f"(its axes: {', '.join(a.axes)})"
                    )
        for ax in a.leader:
            if ax not in a.axes:
                p.append(
                    f"agents[{n}].leader.{ax}: agent kind {a.kind} has no axis '{ax}' "
                    f"(its axes: {', '.join(a.axes)})"
                )
        if isinstance(a, PointMassAgent):
            if len(a.z0) != a.dim:
                p.append(f"agents[{n}].z0: expected {a.dim} values (dim), got {len(a.z0)}")
            if a.v0 is not None and len(a.v0) != a.dim:
                p.append(f"agents[{n}].v0: expected {a.dim} values (dim), got {len(a.v0)}")
    # edges
    g = s.graph
    n_before_ids = len(p)
    if g.topology == "explicit":
        if not g.edges and len(ids) > 1:
            p.append("graph.edges: explicit topology needs at least one edge")
        for n, (a, b) in enumerate(g.edges):
            for k, v in enumerate((a, b)):
                if v not in seen:
                    p.append(f"graph.edges[{n}][{k}]: unknown agent id {v}")
            if a == b:
                p.append(f"graph.edges[{n}]: self-loop on agent {a}")
    for n, o in enumerate(g.overrides):
        for k, v in enumerate(o.between):
            if v not in seen:
                p.append(f"graph.overrides[{n}].between[{k}]: unknown agent id {v}")
    if len(p) > n_before_ids or len(seen) != len(s.agents):
        return p  # the graph checks below assume valid, unique ids
    edges = s.edges()
    # connectivity
    if len(ids) > 1:
        reach = {ids[0]}
        frontier = [ids[0]]
        while frontier:
            v = frontier.pop()
            for a, b in edges:
                for u, w in ((a, b), (b, a)):
                    if u == v and w not in reach:
                        reach.add(w)
                        frontier.append(w)
        missing = sorted(set(ids) - reach)
        if missing:
            p.append(
                f"graph: the graph is disconnected: agents {missing} cannot be reached "
                f"from agent {ids[0]}"
            )
    for a, b in edges:
        if not s.edge_axes(a, b):
            where = "graph"
            if g.topology == "explicit":
                n = next(k for k, e in enumerate(g.edges) if set(e) == {a, b})
                where = f"graph.edges[{n}]"
            p.append(
                f"{where}: edge {a}-{b} joins agents that share no cooperative axis "
                f"({list(s.agent(a).cooperative_axes)} vs {list(s.agent(b).cooperative_axes)})"
            )
    # formation
    f = s.formation
    if f.kind == "offsets":
        for key, v in f.offsets.items():
            try:
                i, j = (int(x) for x in key.split("-"))
            except ValueError:
                p.append(f"formation.offsets.{key}: key must be 'i-j' with agent ids")
                continue
            if i not in seen or j not in seen:
                p.append(f"formation.offsets.{key}: unknown agent id")
                continue
            if (min(i, j), max(i, j)) not in edges:
                p.append(f"formation.offsets.{key}: {i}-{j} is not an edge of the graph")
                continue
            dim = len(s.edge_axes(i, j))
            if len(v) != dim:
                p.append(
                    f"formation.offsets.{key}: expected {dim} values for axes "
                    f"{list(s.edge_axes(i, j))}, got {len(v)}"
                )
                continue
            rev = f.offsets.get(f"{j}-{i}")
            if rev is not None and len(rev) == len(v):
                if any(abs(x + y) > 1e-12 for x, y in zip(v, rev)):
                    p.append(
                        f"formation.offsets.{key}: z*_{i}{j} = {v} is not −z*_{j}{i} = "
                        f"{[-x for x in rev]}"
                    )
    if f.kind == "positions":
        for aid in ids:
            if aid not in f.positions:
                p.append(f"formation.positions: no target position for agent {aid}")
        for aid in f.positions:
            if aid not in seen:
                p.append(f"formation.positions.{aid}: unknown agent id")
    if f.kind == "circle" and not 1 <= len(f.axes) <= 2:
        p.append("formation.axes: a circle needs one or two axes")
    if f.kind == "circle":
        for n, a in enumerate(s.agents):
            missing = [ax for ax in f.axes if ax not in a.cooperative_axes]
            if missing:
                p.append(
                    f"formation.axes: agent {a.id} (agents[{n}]) has no cooperative axis "
                    f"{', '.join(missing)} (its cooperative axes: {list(a.cooperative_axes)})"
                )
    # network
    for key in s.network.channels:
        try:
            i, j = (int(x) for x in key.split("-"))
        except ValueError:
            p.append(f"network.channels.{key}: key must be 'src-dst' with agent ids")
            continue
        if (i, j) not in s.directed_channels():
            p.append(f"network.channels.{key}: {i}->{j} is not a directed channel of the graph")
    return p


def _fmt_loc(loc: Iterable[Any]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in AGENT_KINDS or part in {
            "constant", "uniform", "random_walk", "trace", "none", "bernoulli", "gilbert_elliott",
        }:
            continue  # discriminator tag inserted by pydantic; the user never wrote it
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _pydantic_problems(err: ValidationError) -> list[str]:
    p = []
    for e in err.errors():
        loc = _fmt_loc(e["loc"])
        if e["type"] == "union_tag_invalid":
            ctx = e.get("ctx", {})
            p.append(
                f"{loc}.{ctx.get('discriminator', 'kind').strip(chr(39))}: unknown kind "
                f"{ctx.get('tag')!r} (expected one of {ctx.get('expected_tags')})"
            )
        elif e["type"] == "union_tag_not_found":
            p.append(f"{loc}.kind: missing (expected one of the known kinds)")
        elif e["type"] == "extra_forbidden":
            p.append(f"{loc}: unknown field")
        else:
            p.append(f"{loc}: {e['msg']}")
    return p


def parse_scenario(data: Any, source: str | Path | None = None) -> Scenario:
    """Validate an already-parsed document; raise ScenarioError with every problem."""
    if not isinstance(data, dict):
        raise ScenarioError([f"(top level): expected a mapping, got {type(data).__name__}"])
    try:
        s = Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_pydantic_problems(err)) from None
    problems = _semantic_problems(s)
    if problems:
        raise ScenarioError(problems)
    if source is not None:
        s._source = Path(source)
    return s


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a YAML scenario file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ScenarioError([f"cannot read: {err.strerror}"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ScenarioError([f"not valid YAML{where}: {getattr(err, 'problem', err)}"]) \
            from None
    return parse_scenario(data, source=path)


def scenario_dir(s: Scenario) -> Path:
    """Folder of the scenario file (for relative paths such as delay traces)."""
    return s._source.parent if s._source is not None else Path.cwd()
