"""ArmFrames: the published link transforms compose to the controller's own end-effector
position, follow the URDF's joint tree, and only the URDF's meshes are served."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rpbc_dist.agent_proc.factory import build_dynamics
from rpbc_dist.agent_proc.plant import PlantState
from rpbc_dist.runtime.live_arm import ArmFrames, _joint_tree
from rpbc_dist.schemas.agents import Placement
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper():
    s = load_scenario(ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml")
    # a base that is neither at the origin nor aligned with the world: the placement must count
    base = Placement(xyz=(0.1, -0.2, 0.05), rpy=(0.0, 0.0, 0.7))
    arm = s.agent(0).model_copy(update={"base": base})
    s = s.model_copy(update={"agents": [arm, *s.agents[1:]]})
    return s, ArmFrames(arm, "agent-0/")


def _compose(transforms, frame: str) -> pin.SE3:
    by_child = {t.child: t for t in transforms}
    m = pin.SE3.Identity()
    while frame != "world":
        t = by_child[frame]
        x, y, z, w = t.quat
        m = pin.SE3(pin.Quaternion(w, x, y, z).matrix(), np.array(t.xyz)) * m
        frame = t.parent
    return m


def test_link_transforms_compose_to_the_controllers_end_effector(paper) -> None:
    s, arm = paper
    plant, ctrl = build_dynamics(s, 0)
    rng = np.random.default_rng(0)
    lo, hi = arm.model.lowerPositionLimit, arm.model.upperPositionLimit
    for _ in range(5):
        q = rng.uniform(lo, hi)
        transforms, quat = arm.frames(q)
        z = ctrl.task_state(PlantState(q, np.zeros_like(q))).z
        ee = _compose(transforms, "agent-0/panda_hand_tcp")
        np.testing.assert_allclose(ee.translation, z, atol=1e-12)
        np.testing.assert_allclose(arm.ee_position(q), z, atol=1e-12)
        x, y, zq, w = quat
        np.testing.assert_allclose(pin.Quaternion(w, x, y, zq).matrix(), ee.rotation, atol=1e-9)


def test_tree_is_the_urdfs_and_prefixed(paper) -> None:
    _s, arm = paper
    transforms, _ = arm.frames(pin.neutral(arm.model))
    pairs = {(t.parent, t.child) for t in transforms}
    urdf = {(f"agent-0/{p}", f"agent-0/{c}") for _j, p, c in _joint_tree(arm.urdf)}
    assert pairs - {("world", "agent-0/panda_link0")} == urdf
    assert ("world", "agent-0/panda_link0") in pairs
    assert len({t.child for t in transforms}) == len(transforms)  # one parent per frame
    assert arm.frames([0.0] * 3) is None and arm.frames([np.nan] * arm.nq) is None
    bones = arm.bones()
    assert ("agent-0/panda_link0", pytest.approx((0.0, 0.0, 0.333))) in bones


def test_only_the_urdfs_meshes_are_served(paper) -> None:
    _s, arm = paper
    uris = arm.asset_uris()
    assert len(uris) >= 10 and all(u.startswith("package://example-robot-data/") for u in uris)
    assert arm.asset(uris[0]) == Path(arm._assets[uris[0]]).read_bytes()
    for bad in (
        "package://example-robot-data/robots/panda_description/urdf/panda.urdf",
        "package://example-robot-data/../../../etc/passwd",
        "file:///etc/passwd",
    ):
        assert arm.asset(bad) is None
