"""The mismatched arm plant (rpbc_dist.agent_proc.arm_plant, arm_model.plant_model;
docs/design.md §1.5a): payload, mass scaling, friction, torque interface and encoders."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rpbc_dist.agent_proc.arm_model import load_arm_model, mid_range, plant_model
from rpbc_dist.agent_proc.arm_plant import UrdfArmPlant, noise_stream
from rpbc_dist.agent_proc.urdf_arm import build_urdf_arm
from rpbc_dist.analysis.replay import replay
from rpbc_dist.runner.sim import run_sim, simulate
from rpbc_dist.schemas.agents import ArmPlantOptions
from rpbc_dist.schemas.scenario import ScenarioError, UrdfArmAgent, parse_scenario

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])


def _arm():
    return load_arm_model("panda")


def _plant(**opts) -> tuple[UrdfArmPlant, pin.Model]:
    arm = _arm()
    o = ArmPlantOptions(**opts)
    return UrdfArmPlant(plant_model(arm, o), 1e-3, Q0, options=o, nominal_model=arm.model), arm


def _gravity(model: pin.Model, q: np.ndarray) -> np.ndarray:
    return pin.computeGeneralizedGravity(model, model.createData(), q).copy()


# --------------------------------------------------------------------------- the plant's model
def test_nominal_options_keep_the_controllers_model() -> None:
    arm = _arm()
    assert plant_model(arm, ArmPlantOptions()) is arm.model
    assert plant_model(arm, ArmPlantOptions(viscous_friction=2.0)) is arm.model
    assert ArmPlantOptions().nominal and not ArmPlantOptions(payload_kg=0.1).nominal


def test_payload_adds_the_gravity_torque_of_a_point_mass() -> None:
    """g_plant − g_nom = −J_pᵀ m g for the payload point p (independent route: the Jacobian of
    a frame placed at p)."""
    arm = _arm()
    offset = np.array([0.01, -0.02, 0.05])
    m = 0.75
    pm = plant_model(arm, ArmPlantOptions(payload_kg=m, payload_offset_m=tuple(offset)))
    assert pm is not arm.model
    total = sum(i.mass for i in arm.model.inertias)
    assert sum(i.mass for i in pm.inertias) == pytest.approx(total + m, abs=1e-12)
    probe = pin.Model(arm.model)
    ee = probe.frames[arm.ee_frame_id]
    fid = probe.addFrame(
        pin.Frame(
            "payload",
            ee.parentJoint,
            arm.ee_frame_id,
            ee.placement * pin.SE3(np.eye(3), offset),
            pin.FrameType.OP_FRAME,
        )
    )
    rng = np.random.default_rng(1)
    d = probe.createData()
    for _ in range(5):
        q = mid_range(arm.model) + rng.uniform(-0.5, 0.5, 7)
        pin.computeJointJacobians(probe, d, q)
        pin.updateFramePlacements(probe, d)
        Jp = pin.getFrameJacobian(probe, d, fid, LWA)[:3]
        expected = -Jp.T @ (m * probe.gravity.linear)
        np.testing.assert_allclose(_gravity(pm, q) - _gravity(arm.model, q), expected, atol=1e-10)
    # the controller's model is untouched
    assert sum(i.mass for i in arm.model.inertias) == pytest.approx(total, abs=1e-12)


def test_mass_scale_scales_mass_matrix_and_gravity() -> None:
    arm = _arm()
    pm = plant_model(arm, ArmPlantOptions(mass_scale=1.2))
    q = mid_range(arm.model) + 0.3
    dn, dp = arm.model.createData(), pm.createData()
    Mn = pin.crba(arm.model, dn, q)
    Mp = pin.crba(pm, dp, q)
    np.testing.assert_allclose(np.triu(Mp), 1.2 * np.triu(Mn), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        _gravity(pm, q), 1.2 * _gravity(arm.model, q), rtol=1e-12, atol=1e-12
    )


# --------------------------------------------------------------------------- friction
def test_coulomb_friction_holds_a_joint_below_and_yields_above() -> None:
    """Gravity compensated exactly; a torque of half the Coulomb level on joint 2 leaves the arm
    (practically) at rest, twice the level moves it."""
    for factor, moves in ((0.5, False), (2.0, True)):
        plant, arm = _plant(coulomb_friction=1.0)
        extra = np.zeros(7)
        extra[1] = factor * 1.0
        for _ in range(300):
            plant.apply(_gravity(plant.model, plant.q) + extra)
            plant.step()
        speed = np.abs(plant.true_state().dq).max()
        if moves:
            assert speed > 0.05
        else:
            assert speed <= 1e-4  # creeps below coulomb_velocity at most


def test_viscous_friction_terminal_velocity_and_dissipation() -> None:
    """Constant extra torque τ_e on joint 4 against b q̇ approaches q̇_4 = τ_e/b; without a torque
    the kinetic energy only decreases."""
    b = 4.0
    plant, _ = _plant(viscous_friction=b)
    extra = np.zeros(7)
    extra[3] = 0.2
    for _ in range(1500):
        plant.apply(_gravity(plant.model, plant.q) + extra)
        plant.step()
    assert plant.dq[3] == pytest.approx(0.2 / b, rel=0.03)
    plant, _ = _plant(viscous_friction=[1.0, 1.0, 1.0, 1.0, 0.3, 0.3, 0.3])
    plant.dq = np.full(7, 0.3)
    d = plant.model.createData()
    ke = []
    for _ in range(200):
        M = pin.crba(plant.model, d, plant.q)
        M = np.triu(M) + np.triu(M, 1).T
        ke.append(0.5 * plant.dq @ M @ plant.dq)
        plant.apply(_gravity(plant.model, plant.q))
        plant.step()
    assert all(np.diff(ke) < 0.0) and ke[-1] < 0.8 * ke[0]


def test_per_joint_lists_must_match_the_robot() -> None:
    cfg = UrdfArmAgent(
        id=3, control_rate_hz=1000.0, robot="panda", plant={"viscous_friction": [1.0, 2.0]}
    )
    with pytest.raises(ValueError, match=r"agent 3: plant\.viscous_friction: 2 values .* 7"):
        build_urdf_arm(cfg, dt=1e-3, lam=1.0, seed=0)


# --------------------------------------------------------------------------- torque interface
def test_torque_quantisation_delay_and_noise() -> None:
    plant, _ = _plant(torque_step=0.05, actuation_delay_ticks=1)
    rng = np.random.default_rng(4)
    cmds = [rng.uniform(-5.0, 5.0, 7) for _ in range(4)]
    applied = []
    for c in cmds:
        plant.apply(c)
        applied.append(plant.tau.copy())
    q = [np.round(c / 0.05) * 0.05 for c in cmds]
    np.testing.assert_array_equal(applied[0], q[0])  # the first command fills the line
    for k in range(1, 4):
        np.testing.assert_array_equal(applied[k], q[k - 1])
    assert np.allclose(applied[2] / 0.05, np.round(applied[2] / 0.05), atol=1e-9)

    plant, _ = _plant(torque_noise_std=0.1)
    cmd = np.full(7, 1.0)
    w = []
    for _ in range(4000):
        plant.apply(cmd)
        w.append(plant.tau - cmd)
    w = np.array(w)
    assert w.std() == pytest.approx(0.1, rel=0.05) and abs(w.mean()) < 0.01
    # the first draw of the stream of (seed 0, agent 0, "torque"), added to the command
    expected = cmd + noise_stream(0, 0, "torque").normal(0.0, 0.1, 7)
    np.testing.assert_array_equal(w[0] + cmd, expected)


def test_robot_gravity_compensation_uses_the_true_model() -> None:
    """A payload the controller does not know: the controller's gravity torque lets the arm sag;
    with ``gravity_compensation: robot`` the robot's own (true) gravity holds it."""
    for mode, sags in (("controller", True), ("robot", False)):
        plant, arm = _plant(payload_kg=1.0, gravity_compensation=mode)
        for _ in range(50):
            plant.apply(_gravity(arm.model, plant.q))  # the controller holds with its model
            plant.step()
        if sags:
            assert np.abs(plant.dq).max() > 1e-2
        else:
            assert np.abs(plant.dq).max() < 1e-9


# --------------------------------------------------------------------------- encoders
def test_encoder_noise_and_quantisation() -> None:
    plant, _ = _plant(encoder_noise_std=1e-3, encoder_step=1e-4, velocity_noise_std=0.01)
    plant.dq = np.full(7, 0.2)
    plant.step()  # a fresh reading of the state just set
    err_q, err_v = [], []
    for _ in range(1000):
        ps, ts = plant.read(), plant.true_state()
        again = plant.read()
        np.testing.assert_array_equal(ps.q, again.q)  # one reading per step
        assert np.allclose(ps.q / 1e-4, np.round(ps.q / 1e-4), atol=1e-6)
        err_q.append(ps.q - ts.q)
        err_v.append(ps.dq - ts.dq)
        plant.apply(_gravity(plant.model, plant.q))
        plant.step()
    assert np.std(err_q) == pytest.approx(1e-3 * np.sqrt(1 + 1e-2 / 12), rel=0.05)
    assert np.std(err_v) == pytest.approx(0.01, rel=0.05)


def test_noise_streams_are_independent_and_seeded() -> None:
    """Changing the torque noise does not change the encoder draws; seed and agent id do."""
    a, _ = _plant(encoder_noise_std=1e-3)
    b, _ = _plant(encoder_noise_std=1e-3, torque_noise_std=0.5)
    np.testing.assert_array_equal(a.read().q, b.read().q)
    arm = _arm()
    o = ArmPlantOptions(encoder_noise_std=1e-3)
    other = UrdfArmPlant(arm.model, 1e-3, Q0, options=o, seed=0, agent_id=1)
    assert not np.array_equal(a.read().q, other.read().q)
    again = UrdfArmPlant(arm.model, 1e-3, Q0, options=o, seed=0, agent_id=0)
    np.testing.assert_array_equal(a.read().q, again.read().q)


# --------------------------------------------------------------------------- scenarios
def _scenario(plant: dict, duration: float = 4.0, **robot) -> dict:
    return {
        "name": "mismatch",
        "seed": 5,
        "duration_s": duration,
        "network": {"rate_hz": 100, "default": {"delay": {"kind": "constant", "value_s": 0.02}}},
        "graph": {"topology": "complete"},
        "formation": {"kind": "consensus"},
        "origin": [0.45, 0.0, 0.3],
        "agents": [
            {
                "id": 0,
                "kind": "urdf_arm",
                "control_rate_hz": 1000,
                "eta": 0.015,
                "q0": Q0.tolist(),
                "leader": {"z": {"ref": 0.3, "gain": 1.0}},
                "plant": plant,
            },
            {
                "id": 1,
                "kind": "diff_drive",
                "control_rate_hz": 100,
                "eta": 0.05,
                "pose0": [0.4, 0.05, 0.0],
                "plant": robot,
            },
        ],
    }


def test_schema_errors_name_the_field() -> None:
    doc = _scenario({"payload_kg": -1.0, "viscous_friction": [1.0, -2.0], "torque_step": "x"})
    doc["agents"][1]["plant"] = {"slip": [0.1, 1.5], "wheel_lag": 0.1}
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    text = str(e.value)
    for field in (
        "agents[0].plant.payload_kg",
        "agents[0].plant.viscous_friction[1]",
        "agents[0].plant.torque_step",
        "agents[1].plant.slip[1]",
        "agents[1].plant.wheel_lag: unknown field",
    ):
        assert field in text


@pytest.mark.slow
def test_unknown_payload_and_the_robots_gravity_compensation() -> None:
    """An unknown 0.5 kg payload leaves a leader error (Panda height) of centimetres; with
    ``gravity_compensation: robot`` 1 kg converges like the nominal plant; no run violates
    passivity."""
    out = {}
    for kg, mode in ((0.0, "controller"), (0.5, "controller"), (1.0, "robot")):
        s = parse_scenario(_scenario({"payload_kg": kg, "gravity_compensation": mode}, 8.0))
        sm = simulate(s).summary
        assert sm["passivity"]["violations"] == 0
        out[kg] = sm
    assert out[0.0]["converged"] and out[0.0]["final_leader_error_m"] < 1e-3
    assert not out[0.5]["converged"] and out[0.5]["final_leader_error_m"] > 5e-3
    assert out[1.0]["converged"]
    assert out[1.0]["final_leader_error_m"] == pytest.approx(
        out[0.0]["final_leader_error_m"], abs=1e-5
    )


@pytest.mark.slow
def test_replay_with_every_mismatch_is_bit_exact(tmp_path) -> None:
    plant = {
        "payload_kg": 0.3,
        "mass_scale": 1.1,
        "viscous_friction": 0.1,
        "coulomb_friction": 0.05,
        "torque_noise_std": 0.01,
        "torque_step": 0.001,
        "encoder_noise_std": 1e-5,
        "encoder_step": 1e-5,
        "velocity_noise_std": 1e-4,
        "velocity_step": 1e-4,
        "actuation_delay_ticks": 1,
    }
    s = parse_scenario(_scenario(plant, duration=1.5, wheel_lag_s=0.05, slip=[0.05, 0.1]))
    res = run_sim(s, tmp_path, progress=False)
    assert res.summary["passivity"]["violations"] == 0
    for a in (0, 1):
        r = replay(tmp_path, a)
        assert r.ticks > 0 and r.max_abs_diff == 0.0, r.per_field
