"""What the live view needs of a fixed-base arm: its URDF, link tree and link frames.

Foxglove's 3D panel draws a URDF (a ``robot_description``) from the transform tree: every link
is placed by the transform ``parent link → child link`` of its URDF joint, the root link by
``world → root``.  :class:`ArmFrames` computes exactly those transforms from the joint angles
an agent publishes (pinocchio forward kinematics of the same model the agent simulates, the
base placement of the scenario applied), with every frame name prefixed by ``<agent>/`` so
that several arms can share one scene (the layout's URDF layer uses the same frame prefix).

Meshes: the URDF refers to them as ``package://example-robot-data/...``; :meth:`ArmFrames.asset`
resolves exactly the URIs of the served URDF (nothing else) for the Foxglove asset handler.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from rpbc_dist.agent_proc.urdf_arm import example_robot_data_dir, load_arm_model
from rpbc_dist.schemas.agents import UrdfArmAgent

__all__ = ["ArmFrames", "Transform", "quat_xyzw"]

WORLD = "world"
_PACKAGE = "package://"


@dataclass(frozen=True)
class Transform:
    """Pose of ``child`` in ``parent``: translation [m] and quaternion (x, y, z, w)."""

    parent: str
    child: str
    xyz: tuple[float, float, float]
    quat: tuple[float, float, float, float]


def quat_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix."""
    q = pin.Quaternion(np.asarray(rot, dtype=float))
    q.normalize()
    return (float(q.x), float(q.y), float(q.z), float(q.w))


def _se3_transform(parent: str, child: str, m: pin.SE3) -> Transform:
    t = m.translation
    return Transform(parent, child, (float(t[0]), float(t[1]), float(t[2])), quat_xyzw(m.rotation))


def _joint_tree(urdf_text: str) -> list[tuple[str, str, str]]:
    """(joint, parent link, child link) of every URDF joint, in file order."""
    root = ET.fromstring(urdf_text)
    out = []
    for j in root.iter("joint"):
        p, c = j.find("parent"), j.find("child")
        if p is not None and c is not None:
            out.append((j.get("name", ""), p.get("link", ""), c.get("link", "")))
    return out


def _mesh_uris(urdf_text: str) -> list[str]:
    root = ET.fromstring(urdf_text)
    return sorted({m.get("filename", "") for m in root.iter("mesh") if m.get("filename")})


class ArmFrames:
    """Link frames of one arm agent for the live view (module docstring).

    Args:
        cfg: the arm's scenario entry.
        prefix: frame-name prefix, ``"agent-<id>/"``.
    """

    def __init__(self, cfg: UrdfArmAgent, prefix: str) -> None:
        arm = load_arm_model(cfg.robot, cfg.ee_frame, cfg.base)
        self.prefix = prefix
        self.model = arm.model
        self.data = self.model.createData()
        self.base = arm.base
        self.ee_frame_id = arm.ee_frame_id
        self.urdf_path = arm.urdf_path
        self.urdf = arm.urdf_path.read_text()
        self.nq = self.model.nq
        links = {f.name: i for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}
        tree = [(p, c) for _j, p, c in _joint_tree(self.urdf) if p in links and c in links]
        children = {c for _p, c in tree}
        roots = [n for n in links if n not in children and any(p == n for p, _c in tree)]
        #: the URDF's root link (its pose in the world is the scenario's base placement)
        self.root = roots[0] if roots else next(iter(links))
        self._tree = [(p, c, links[p], links[c]) for p, c in tree]
        self._root_id = links[self.root]
        self._assets = self._asset_map()

    # ------------------------------------------------------------------ kinematics
    def frames(
        self, q: list[float] | np.ndarray
    ) -> tuple[list[Transform], tuple[float, float, float, float]] | None:
        """At joint angles ``q`` [rad] (one forward-kinematics pass): ``world → <prefix>root``
        and every ``<prefix>parent → <prefix>child`` link transform, and the end effector's
        world orientation (x, y, z, w); ``None`` if ``q`` has the wrong size."""
        qa = np.asarray(q, dtype=float)
        if qa.shape != (self.nq,) or not np.all(np.isfinite(qa)):
            return None
        pin.framesForwardKinematics(self.model, self.data, qa)
        o = self.data.oMf
        pre = self.prefix
        out = [_se3_transform(WORLD, pre + self.root, self.base * o[self._root_id])]
        for p, c, ip, ic in self._tree:
            out.append(_se3_transform(pre + p, pre + c, o[ip].actInv(o[ic])))
        return out, quat_xyzw(self.base.rotation @ o[self.ee_frame_id].rotation)

    def ee_position(self, q: list[float] | np.ndarray) -> np.ndarray | None:
        """World position [m] of the end-effector frame at ``q``."""
        qa = np.asarray(q, dtype=float)
        if qa.shape != (self.nq,) or not np.all(np.isfinite(qa)):
            return None
        pin.framesForwardKinematics(self.model, self.data, qa)
        return np.array((self.base * self.data.oMf[self.ee_frame_id]).translation)

    def bones(self) -> list[tuple[str, tuple[float, float, float]]]:
        """(frame, child origin in that frame) of every link with a child whose origin is not
        its own: the segments of a stick figure, fixed in the link frames (the neutral pose
        gives the constant joint offsets)."""
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        o = self.data.oMf
        out = []
        for p, _c, ip, ic in self._tree:
            t = o[ip].actInv(o[ic]).translation
            if float(np.linalg.norm(t)) > 1e-4:
                out.append((self.prefix + p, (float(t[0]), float(t[1]), float(t[2]))))
        return out

    # ------------------------------------------------------------------ assets
    def _asset_map(self) -> dict[str, Path]:
        """``package://`` URI → file, for the meshes of the URDF that exist on disk."""
        out: dict[str, Path] = {}
        try:
            share = example_robot_data_dir().parent  # .../share/example-robot-data
        except FileNotFoundError:
            share = None
        for uri in _mesh_uris(self.urdf):
            if uri.startswith(_PACKAGE) and share is not None:
                pkg, _, rel = uri[len(_PACKAGE) :].partition("/")
                path = (share / rel) if pkg == share.name else None
            elif uri.startswith("file://"):
                path = Path(uri[len("file://") :])
            else:
                path = (self.urdf_path.parent / uri) if "://" not in uri else None
            if path is not None and path.is_file():
                out[uri] = path
        return out

    def asset_uris(self) -> list[str]:
        """The mesh URIs :meth:`asset` serves."""
        return sorted(self._assets)

    def asset(self, uri: str) -> bytes | None:
        """The bytes of a mesh of the URDF, or ``None`` for any other URI."""
        path = self._assets.get(uri)
        if path is None:
            return None
        try:
            return path.read_bytes()
        except OSError:
            return None
