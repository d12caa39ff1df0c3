"""Fixed-base manipulator from a URDF (pinocchio): plant and r-passive local controller.

Cooperative coordinates (docs/design.md §1.1): z = world position [m] of the end-effector frame,
ż = J(q) q̇ [m/s] with J the translational rows of the frame Jacobian expressed in the world
frame.  The base of the robot sits at the world pose ``cfg.base`` = (R_b, p_b), so

    z = R_b p_ee(q) + p_b,     J = R_b J_b(q),     J̇ q̇ = R_b (J̇_b q̇)

where p_ee, J_b, J̇_b are pinocchio's, in the robot's base frame, LOCAL_WORLD_ALIGNED.  Gravity
g_w = (0, 0, −9.81) m/s² acts along the world z axis; the model's gravity is set to R_bᵀ g_w.

Local law (docs/design.md §1.5, acceleration form of paper Theorems 2–4)::

    z̈_des = (τ_c − γ ż)/η − λ ż                           # eq. (36) with M_z⁻¹ = η⁻¹ I
    q̈_des = J⁺ (z̈_des − J̇ q̇) + (I − J⁺J) a_null           # eqs. (26a), (32)
    a_null = −k_jl (q − q_mid) − κ q̇                        # quadratic mid-range potential
    τ      = M q̈_des + C q̇ + g = RNEA(q, q̇, q̈_des)        # eq. (29), one RNEA call

With the true model, forward dynamics gives q̈ = q̈_des, hence z̈ = J q̈ + J̇ q̇ = z̈_des and
η ṙ = τ_c − γ ż with r = ż + λ z: the agent is r-passive w.r.t. V = ½ η |r|² + ½ λ γ |z|²,
S = γ |ż|² (eq. 38).  Because J (I − J⁺J) = 0 (eq. 30) the null-space term cannot change ż.

Notes
-----
* J̇ q̇ is pinocchio's analytic ``getFrameJacobianTimeVariation`` (LOCAL_WORLD_ALIGNED) times q̇,
  which is the *classical* acceleration of the frame origin at q̈ = 0 (not the linear part of the
  spatial acceleration, which lacks ω × v).  No numerical differentiation.
* J⁺ = Jᵀ (J Jᵀ)⁻¹, the plain right pseudo-inverse, whenever the smallest singular value σ_min of J
  is ≥ ``sigma_min`` (default 0.01 m/rad); below, the variable-damping least-squares inverse
  J⁺ = Jᵀ (J Jᵀ + ρ² I)⁻¹ with ρ² = (1 − (σ_min/ε)²) ρ_max² (Nakamura; Chiaverini 1997) is used
  and ``events["singularity_damping"]`` counts the ticks.  Only in that regime the identity
  η ṙ = τ_c − γ ż is approximate.
* Null-space law: a_null = −k_jl (q − q_mid) − κ q̇, the gradient of the quadratic potential
  ½ k_jl |q − q_mid|² around the joints' mid-range plus joint damping, as in docs/design.md
  §1.5 and the
  paper's experiment ("quadratic local potential around the central angle of the joints"); the
  projected damping −(I − J⁺J) κ q̇ equals the anchor implementation's κ joint damping with its
  task-space compensation.  In the acceleration form both gains are per unit inertia:
  k_jl [1/s²], κ [1/s] (the rigid-body model multiplies by M inside RNEA).  Joints without finite
  limits (continuous joints) get k_jl = 0.
"""

from __future__ import annotations

import importlib.metadata
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from rpbc_dist.agent_proc.plant import LocalController, Plant, PlantState, TaskState
from rpbc_dist.schemas.scenario import Placement, UrdfArmAgent

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: world gravity [m/s²]; the world z axis points up
GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])
#: Panda TCP offset along the hand z axis [m] (as ``panda_hand_tcp_joint`` in franka_description)
PANDA_TCP_OFFSET_M = 0.1034
_ERD_REL = Path("share") / "example-robot-data" / "robots"


@dataclass(frozen=True)
class RobotSpec:
    """A robot shipped with example-robot-data."""

    urdf: str  #: path relative to the ``robots`` folder
    ee_frames: tuple[str, ...]  #: default end-effector frame candidates, first present wins
    locked_joints: tuple[str, ...] = ()  #: joints fixed at their neutral position


KNOWN_ROBOTS: dict[str, RobotSpec] = {
    "panda": RobotSpec(
        "panda_description/urdf/panda.urdf",
        ("panda_hand_tcp",),
        ("panda_finger_joint1", "panda_finger_joint2"),
    ),
    "ur5": RobotSpec("ur_description/urdf/ur5_robot.urdf", ("tool0", "ee_link")),
    "ur10": RobotSpec("ur_description/urdf/ur10_robot.urdf", ("tool0", "ee_link")),
    "xarm7": RobotSpec("xarm_description/urdf/xarm7.urdf", ("link_eef", "link7")),
}


# --------------------------------------------------------------------------- model loading
def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data package.

    Searched in order: ``$EXAMPLE_ROBOT_DATA_DIR``; the installed distribution's files
    (``importlib.metadata``); the cmeel prefix that holds pinocchio; every ``cmeel.prefix`` under
    ``sys.path`` and ``sys.prefix``; ``/opt/openrobots``.
    """
    candidates: list[Path] = []
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    if env:
        candidates.append(Path(env))
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        candidates.append(Path(str(dist.locate_file(Path("cmeel.prefix") / _ERD_REL))))
    except importlib.metadata.PackageNotFoundError:
        pass
    pin_file = Path(pin.__file__).resolve()
    # <prefix>/lib/pythonX.Y/site-packages/pinocchio/__init__.py
    if len(pin_file.parents) > 4:
        candidates.append(pin_file.parents[4] / _ERD_REL)
    for p in [*sys.path, sys.prefix]:
        if p:
            candidates.append(Path(p) / "cmeel.prefix" / _ERD_REL)
    candidates.append(Path("/opt/openrobots") / _ERD_REL)
    for c in candidates:
        if (c / "panda_description").is_dir():
            return c
    raise FileNotFoundError(
        "example-robot-data robots folder not found; searched: "
        + ", ".join(str(c) for c in candidates)
    )


def _frame_parent(frame: pin.Frame) -> int:
    return int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)


def _placement_se3(base: Placement) -> pin.SE3:
    """World pose of the robot base from (xyz [m], rpy [rad]) (URDF convention R = Rz Ry Rx)."""
    rot = pin.rpy.rpyToMatrix(*map(float, base.rpy))
    return pin.SE3(rot, np.array(base.xyz, dtype=float))


@dataclass
class ArmModel:
    """A pinocchio model with its end-effector frame and world placement of the base."""

    name: str
    model: pin.Model
    ee_frame: str
    ee_frame_id: int
    base: pin.SE3  #: world pose of the base
    urdf_path: Path

    @property
    def R_base(self) -> np.ndarray:
        """Rotation of the base frame in the world frame (3 × 3)."""
        return np.array(self.base.rotation)

    @property
    def p_base(self) -> np.ndarray:
        """Position of the base frame's origin in the world frame [m]."""
        return np.array(self.base.translation)


def load_arm_model(
    robot: str, ee_frame: str | None = None, base: Placement | None = None
) -> ArmModel:
    """Build the pinocchio model of ``robot`` (a known name or a URDF path).

    Panda: the finger joints are locked (``buildReducedModel`` at the neutral finger position),
    leaving the 7 arm joints.  Gravity is set to R_bᵀ g_w so that the base placement is physical.
    """
    base = base if base is not None else Placement()
    spec = KNOWN_ROBOTS.get(robot)
    if spec is not None:
        urdf_path = example_robot_data_dir() / spec.urdf
    else:
        urdf_path = Path(robot).expanduser()
        if not urdf_path.is_file():
            raise ValueError(
                f"robot {robot!r} is neither a known robot ({', '.join(sorted(KNOWN_ROBOTS))}) "
                "nor an existing URDF file"
            )
        spec = RobotSpec(str(urdf_path), ())
    model = pin.buildModelFromUrdf(str(urdf_path))

    wanted = ee_frame if ee_frame is not None else (spec.ee_frames or (None,))[0]
    if (
        wanted == "panda_hand_tcp"
        and not model.existFrame("panda_hand_tcp")
        and model.existFrame("panda_hand")
    ):
        # Older panda URDFs lack the TCP frame: add it as an operational frame 0.1034 m along
        # the hand's z axis from ``panda_hand`` (the hand → TCP transform of franka_description).
        hand_id = model.getFrameId("panda_hand")
        hand = model.frames[hand_id]
        offset = pin.SE3(np.eye(3), np.array([0.0, 0.0, PANDA_TCP_OFFSET_M]))
        model.addFrame(
            pin.Frame(
                "panda_hand_tcp",
                _frame_parent(hand),
                hand_id,
                hand.placement * offset,
                pin.FrameType.OP_FRAME,
            )
        )

    if spec.locked_joints:
        ids = [model.getJointId(j) for j in spec.locked_joints if model.existJointName(j)]
        if ids:
            model = pin.buildReducedModel(model, ids, pin.neutral(model))

    rot_base = pin.rpy.rpyToMatrix(*map(float, base.rpy))
    model.gravity = pin.Motion(rot_base.T @ GRAVITY_WORLD, np.zeros(3))

    if ee_frame is None:
        ee_frame = next((f for f in spec.ee_frames if model.existFrame(f)), None)
        if ee_frame is None:  # last body frame of the model
            bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
            ee_frame = bodies[-1] if bodies else model.frames[model.nframes - 1].name
    if not model.existFrame(ee_frame):
        raise ValueError(
            f"ee_frame {ee_frame!r} not in {urdf_path.name}; frames: "
            + ", ".join(f.name for f in model.frames)
        )
    return ArmModel(
        name=robot,
        model=model,
        ee_frame=ee_frame,
        ee_frame_id=model.getFrameId(ee_frame),
        base=_placement_se3(base),
        urdf_path=urdf_path,
    )


def _limited_dofs(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(idx_q, idx_v, lower, upper) of the 1-DoF joints (nq = nv = 1) with finite limits."""
    iq, iv = [], []
    for j in model.joints[1:]:
        if j.nq == 1 and j.nv == 1:
            lo, hi = model.lowerPositionLimit[j.idx_q], model.upperPositionLimit[j.idx_q]
            if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
                iq.append(j.idx_q)
                iv.append(j.idx_v)
    iq_a, iv_a = np.array(iq, dtype=int), np.array(iv, dtype=int)
    return iq_a, iv_a, model.lowerPositionLimit[iq_a].copy(), model.upperPositionLimit[iq_a].copy()


def mid_range(model: pin.Model) -> np.ndarray:
    """q_mid: the joints' mid-range ½(lower + upper) [rad]; neutral where limits are infinite."""
    q = pin.neutral(model)
    iq, _, lo, hi = _limited_dofs(model)
    q[iq] = 0.5 * (lo + hi)
    return q


# --------------------------------------------------------------------------- plant
class UrdfArmPlant(Plant):
    """Rigid-body arm M(q) q̈ + C(q, q̇) q̇ + g(q) = τ, semi-implicit Euler at ``dt`` [s].

    ``step``: q̈ = ABA(q, q̇, τ);  q̇ ← q̇ + q̈ Δt;  q ← q ⊕ q̇ Δt (``pinocchio.integrate``).
    Torques are clipped to ±``tau_limit`` [N m] (``events["torque_saturation"]``: ticks with a
    clip).  A joint leaving [lower, upper] is clamped to the limit and its velocity into the limit
    zeroed (``events["joint_limit"]``: ticks).  |q̇| above the model's velocity limit is only
    counted (``events["velocity_limit"]``: ticks) — a real arm would trigger a reflex stop.
    Non-positive or missing effort/velocity limits in the URDF mean "unlimited".
    """

    def __init__(
        self,
        model: pin.Model,
        dt: float,
        q0: np.ndarray,
        tau_limit: np.ndarray | None = None,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.model = model
        self.data = model.createData()
        self.dt = float(dt)
        self.q = np.array(q0, dtype=float)
        if self.q.shape != (model.nq,):
            raise ValueError(f"q0 has length {self.q.size}, the model has nq = {model.nq}")
        self.dq = np.zeros(model.nv)
        self.tau = np.zeros(model.nv)
        if tau_limit is None:
            tau_limit = np.asarray(model.effortLimit, dtype=float)
        lim = np.array(tau_limit, dtype=float)
        self.tau_limit = np.where(lim > 0.0, lim, np.inf)
        vlim = np.asarray(model.velocityLimit, dtype=float)
        self.velocity_limit = np.where(vlim > 0.0, vlim, np.inf)
        self._iq, self._iv, self._lo, self._hi = _limited_dofs(model)
        self.events: dict[str, int] = {
            "torque_saturation": 0,
            "joint_limit": 0,
            "velocity_limit": 0,
        }

    def restore(self, snap: dict[str, list[float]]) -> None:
        """Resume at the joint state of a :meth:`snapshot` (q [rad], q̇ [rad/s])."""
        self.q = np.array(snap["q"], dtype=float)
        self.dq = np.array(snap["dq"], dtype=float)

    def read(self) -> PlantState:
        """Measured joint state q [rad], q̇ [rad/s] (copies)."""
        return PlantState(self.q.copy(), self.dq.copy())

    def apply(self, command: np.ndarray) -> None:
        """Hold joint torques τ [N m] (clipped at ±tau_limit) for the next step."""
        tau = np.asarray(command, dtype=float)
        if tau.shape != (self.model.nv,):
            raise ValueError(f"torque command has shape {tau.shape}, expected ({self.model.nv},)")
        if not np.isfinite(tau).all():
            raise ValueError(f"non-finite torque command {tau}")
        clipped = np.clip(tau, -self.tau_limit, self.tau_limit)
        if (clipped != tau).any():
            self.events["torque_saturation"] += 1
        self.tau = clipped

    def step(self) -> None:
        """Forward dynamics (pinocchio ABA) with the held torques over Δt, semi-implicit Euler;
        joint, velocity and torque limits are enforced and counted."""
        ddq = pin.aba(self.model, self.data, self.q, self.dq, self.tau)
        dq = self.dq + ddq * self.dt
        q = pin.integrate(self.model, self.q, dq * self.dt)
        if self._iq.size:
            qj = q[self._iq]
            below, above = qj < self._lo, qj > self._hi
            if below.any() or above.any():
                self.events["joint_limit"] += 1
                q[self._iq] = np.clip(qj, self._lo, self._hi)
                vj = dq[self._iv]
                dq[self._iv] = np.where(
                    below, np.maximum(vj, 0.0), np.where(above, np.minimum(vj, 0.0), vj)
                )
        if (np.abs(dq) > self.velocity_limit).any():
            self.events["velocity_limit"] += 1
        self.q, self.dq = q, dq


# --------------------------------------------------------------------------- controller
class UrdfArmController(LocalController):
    """r-passive end-effector law η ṙ = τ_c − γ ż (docs/design.md §1.5) with a null-space subtask.

    Kinematics (z, ż, J, J̇q̇) are computed once per distinct (q, q̇) and reused by
    :meth:`task_state` and :meth:`command` in the same tick.
    """

    axes: tuple[str, ...] = ("x", "y", "z")

    def __init__(
        self,
        arm: ArmModel,
        lam: float,
        eta: float,
        gamma: float,
        joint_limit_gain: float,
        kappa: float,
        q_mid: np.ndarray | None = None,
        sigma_min: float = 1e-2,
        damping_max: float = 5e-2,
    ) -> None:
        self.arm = arm
        self.model = arm.model
        self.data = arm.model.createData()
        self.fid = arm.ee_frame_id
        self.R = arm.R_base
        self.p = arm.p_base
        self.lam, self.eta, self.gamma = float(lam), float(eta), float(gamma)
        self.kappa = float(kappa)
        self.q_mid = mid_range(self.model) if q_mid is None else np.array(q_mid, dtype=float)
        # per-DoF stiffness of the mid-range potential: k_jl on limited joints, 0 elsewhere
        self.k_null = np.zeros(self.model.nv)
        _, iv, _, _ = _limited_dofs(self.model)
        self.k_null[iv] = float(joint_limit_gain)
        self._simple_q = self.model.nq == self.model.nv and all(
            j.nq == 1 for j in self.model.joints[1:]
        )
        self.sigma_min = float(sigma_min)
        self.damping_max = float(damping_max)
        self.events: dict[str, int] = {"singularity_damping": 0}
        self._key_q: np.ndarray | None = None
        self._key_dq: np.ndarray | None = None
        self._kin: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    # ---------------------------------------------------------------- kinematics
    def kinematics(
        self, q: np.ndarray, dq: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(z [m], ż [m/s], J [m/rad] (3×n), J̇q̇ [m/s²]), all in the world frame."""
        if (
            self._kin is not None
            and np.array_equal(q, self._key_q)
            and np.array_equal(dq, self._key_dq)
        ):
            return self._kin
        m, d, fid, R = self.model, self.data, self.fid, self.R
        pin.computeJointJacobiansTimeVariation(m, d, q, dq)  # also forward kinematics (q, q̇)
        J = R @ pin.getFrameJacobian(m, d, fid, _LWA)[:3]
        dJdq = R @ (pin.getFrameJacobianTimeVariation(m, d, fid, _LWA)[:3] @ dq)
        z = R @ pin.updateFramePlacement(m, d, fid).translation + self.p
        zdot = J @ dq
        self._key_q, self._key_dq = q.copy(), dq.copy()
        self._kin = (z, zdot, J, dJdq)
        return self._kin

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """World translational Jacobian J(q) (3×n) [m/rad]."""
        return self.kinematics(np.asarray(q, float), np.zeros(self.model.nv))[2]

    def _gram_inverse_solve(self, J: np.ndarray, x: np.ndarray) -> np.ndarray:
        """(J Jᵀ + ρ² I)⁻¹ x with ρ = 0 unless σ_min(J) < ``sigma_min`` (variable damping)."""
        A = J @ J.T
        s2 = np.linalg.eigvalsh(A)[0]
        eps2 = self.sigma_min * self.sigma_min
        if s2 < eps2:
            self.events["singularity_damping"] += 1
            rho2 = (1.0 - max(s2, 0.0) / eps2) * self.damping_max**2
            A = A + rho2 * np.eye(A.shape[0])
        return np.linalg.solve(A, x)

    def pinv(self, J: np.ndarray) -> np.ndarray:
        """J⁺ (n×3) as used by :meth:`command`."""
        return J.T @ self._gram_inverse_solve(J, np.eye(J.shape[0]))

    def null_projector(self, q: np.ndarray) -> np.ndarray:
        """N = I − J⁺J (n×n) at q (eq. 30)."""
        J = self.jacobian(q)
        return np.eye(self.model.nv) - self.pinv(J) @ J

    def null_acceleration(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """a_null = −k_jl (q − q_mid) − κ q̇ [rad/s²] (before projection)."""
        if self._simple_q:
            dqm = q - self.q_mid
        else:
            dqm = pin.difference(self.model, self.q_mid, q)
        return -self.k_null * dqm - self.kappa * dq

    # ---------------------------------------------------------------- LocalController
    def task_state(self, ps: PlantState) -> TaskState:
        """End-effector position z [m] and velocity ż = J q̇ [m/s] in the world frame."""
        z, zdot, _, _ = self.kinematics(ps.q, ps.dq)
        return TaskState(z.copy(), zdot.copy())

    def desired_joint_acceleration(self, ps: PlantState, tau_c: np.ndarray) -> np.ndarray:
        """q̈_des = J⁺(z̈_des − J̇q̇) + (I − J⁺J) a_null [rad/s²] (eqs. 26a, 32, 36)."""
        q, dq = ps.q, ps.dq
        _, zdot, J, dJdq = self.kinematics(q, dq)
        zdd = (np.asarray(tau_c, dtype=float) - self.gamma * zdot) / self.eta - self.lam * zdot
        a0 = self.null_acceleration(q, dq)
        # J⁺ x + (I − J⁺J) a0 = a0 + J⁺ (x − J a0): one 3×3 solve
        return a0 + J.T @ self._gram_inverse_solve(J, zdd - dJdq - J @ a0)

    def command(self, ps: PlantState, tau_c: np.ndarray) -> np.ndarray:
        """Joint torques τ = M q̈_des + C q̇ + g [N m] (one RNEA call, eq. 29)."""
        ddq = self.desired_joint_acceleration(ps, tau_c)
        return pin.rnea(self.model, self.data, ps.q, ps.dq, ddq)


# --------------------------------------------------------------------------- builder
def build_urdf_arm(
    cfg: UrdfArmAgent, dt: float, lam: float, seed: int
) -> tuple[UrdfArmPlant, UrdfArmController]:
    """Plant and controller of a URDF arm agent (``seed`` unused: the arm model is noise-free)."""
    del seed
    arm = load_arm_model(cfg.robot, cfg.ee_frame, cfg.base)
    model = arm.model
    if cfg.q0 is not None:
        q0 = np.array(cfg.q0, dtype=float)
        if q0.shape != (model.nq,):
            raise ValueError(
                f"agent {cfg.id}: q0 has {q0.size} entries but robot {cfg.robot!r} has "
                f"nq = {model.nq} joint coordinates"
            )
    else:
        q0 = mid_range(model)
    effort = np.asarray(model.effortLimit, dtype=float)
    tau_limit = np.where(effort > 0.0, cfg.torque_limit_scale * effort, np.inf)
    plant = UrdfArmPlant(model, dt, q0, tau_limit)
    ctrl = UrdfArmController(
        arm,
        lam=lam,
        eta=cfg.eta,
        gamma=cfg.gamma,
        joint_limit_gain=cfg.joint_limit_gain,
        kappa=cfg.kappa,
    )
    return plant, ctrl
