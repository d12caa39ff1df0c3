"""Agent models of a scenario (``agents:``): point mass, URDF arm, differential drive.

Every agent has an id, a control rate, the cooperative mass and damping, the task axes it shares
with its neighbours and optional leader axes; each kind adds its plant's parameters.  The
``kind`` field selects the model (:data:`Agent` is the discriminated union).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from rpbc_dist.schemas.base import AXES, Axis, StrictModel

__all__ = [
    "AGENT_KINDS",
    "Agent",
    "AgentModel",
    "DiffDriveAgent",
    "LeaderAxis",
    "Placement",
    "PointMassAgent",
    "UrdfArmAgent",
]


class LeaderAxis(StrictModel):
    """Leader term on one task axis: τ* = K*(λ z* − r) (docs/design.md §1.2, paper eq. 24)."""

    ref: float = Field(description="reference z*_i on this axis [m]")
    gain: float = Field(1.0, ge=0.0, description="leader gain K*_i [N s/m]")


class Placement(StrictModel):
    """Rigid placement of a fixed-base robot's base in the world frame."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


class _AgentBase(StrictModel):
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
        """The agent's task axes, in (x, y, z) order."""
        raise NotImplementedError

    @property
    def cooperative_axes(self) -> tuple[str, ...]:
        chosen = self.axes if self.coop_axes is None else tuple(self.coop_axes)
        return tuple(a for a in AXES if a in chosen)


class PointMassAgent(_AgentBase):
    """An l-dimensional point mass m z̈ = u under the r-passive law (docs/design.md §1.5)."""

    kind: Literal["point_mass"] = "point_mass"
    dim: int = Field(2, ge=1, le=3, description="number of task axes (x, y, z in order)")
    mass: float = Field(1.0, gt=0.0, description="physical mass m [kg]")
    z0: list[float] = Field(description="initial position [m]")
    v0: list[float] | None = Field(None, description="initial velocity [m/s]; default 0")

    @property
    def axes(self) -> tuple[str, ...]:
        """The agent's task axes, in (x, y, z) order."""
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
        """The agent's task axes, in (x, y, z) order."""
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
        """The agent's task axes, in (x, y, z) order."""
        return ("x", "y")


Agent = Annotated[PointMassAgent | UrdfArmAgent | DiffDriveAgent, Field(discriminator="kind")]
AGENT_KINDS = ("point_mass", "urdf_arm", "diff_drive")
AgentModel = PointMassAgent | UrdfArmAgent | DiffDriveAgent
