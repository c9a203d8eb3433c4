"""The simulated Nao: loading the MJCF, versions, joint tables.

``load_nao("v5")`` (default; V4/V5/V6 share the arm kinematics) or ``load_nao("v3.2")``,
the thesis' 2011 robot: 90 mm upper arm, 50.55 mm lower arm, no elbow y-offset, and a
shoulder roll range of 0..pi/2 in magnitude (the clipping of the thesis' Fig. 2.8a).
The V3.2 values other than the 90 mm upper arm (which the brief states) are SoftBank's
V3.x documentation figures as we have them; treat them as approximate.

The thesis' joint names map to the Nao's as follows (with the marker plates aligned
to the Nao link frames, x along the arm; see ``THESIS_TO_NAO``):

=================  ===============  ==========================================
thesis (ch. 2)     Nao joint        why
=================  ===============  ==========================================
shoulder yaw       ShoulderRoll     rotation about the torso's z axis (alpha)
shoulder pitch     ShoulderPitch    rotation about y (beta)
elbow yaw          ElbowRoll        rotation about the upper arm's z (alpha)
elbow roll         ElbowYaw         rotation about the upper arm's long x axis
=================  ===============  ==========================================
"""

from __future__ import annotations

import dataclasses
from importlib import resources

import mujoco
import numpy as np

from hrijax.sim._mjx import mjx

__all__ = ["ARM_JOINTS", "THESIS_TO_NAO", "VELOCITY_LIMITS", "Nao", "load_nao"]

ARM_JOINTS = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")

# thesis angle -> Nao joint (prefix "R" or "L" for the arm)
THESIS_TO_NAO = {
    "shoulder_yaw": "ShoulderRoll",
    "shoulder_pitch": "ShoulderPitch",
    "elbow_yaw": "ElbowRoll",
    "elbow_roll": "ElbowYaw",
}

# rad/s, SoftBank's documented joint speed limits (same on both sides)
VELOCITY_LIMITS = {
    "HeadYaw": 8.26797,
    "HeadPitch": 7.19407,
    "ShoulderPitch": 8.26797,
    "ShoulderRoll": 7.19407,
    "ElbowYaw": 8.26797,
    "ElbowRoll": 7.19407,
    "WristYaw": 24.6229,
}

VERSIONS = ("v5", "v4", "v6", "v3.2")

# rest pose (left, right), rad: close to SoftBank's "StandInit" arm posture
HOME = {
    "ShoulderPitch": (1.4, 1.4),
    "ShoulderRoll": (0.3, -0.3),
    "ElbowYaw": (-1.4, 1.4),
    "ElbowRoll": (-1.0, 1.0),
    "WristYaw": (0.0, 0.0),
}


@dataclasses.dataclass(frozen=True, eq=False)
class Nao:
    """A loaded Nao: the C model, its MJX counterpart and joint tables.

    Attributes:
      version: ``"v5"``, ``"v4"``, ``"v6"`` or ``"v3.2"``.
      mj: ``mujoco.MjModel`` (float64, for C MuJoCo).
      mjx: ``mjx.Model`` (for jit/vmap).
      joint_names: ``(nq,)`` joint names in qpos order (hinges: qpos index = joint index).
      lower, upper: ``(nq,)`` joint ranges, rad.
      velocity_limit: ``(nq,)`` rad/s.
      home: ``(nq,)`` an in-range rest pose (arms hanging, elbows bent, head level).
    """

    version: str
    mj: mujoco.MjModel
    mjx: mjx.Model
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    home: np.ndarray

    def joint_index(self, name: str) -> int:
        """qpos index of a joint by name (``"RShoulderRoll"``)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ValueError(f"unknown joint {name!r}; joints are {self.joint_names}") from None

    def arm_indices(self, side: str = "R", joints=ARM_JOINTS) -> np.ndarray:
        """qpos indices of an arm's joints, ``side`` ``"R"`` or ``"L"``."""
        if side not in ("R", "L"):
            raise ValueError(f"side must be 'R' or 'L', got {side!r}")
        return np.array([self.joint_index(side + j) for j in joints])

    def site_id(self, name: str) -> int:
        """MuJoCo id of a site (``"RHand"``, ``"torso_plate"``, ...)."""
        i = mujoco.mj_name2id(self.mj, mujoco.mjtObj.mjOBJ_SITE, name)
        if i < 0:
            names = [self.mj.site(k).name for k in range(self.mj.nsite)]
            raise ValueError(f"unknown site {name!r}; sites are {names}")
        return int(i)


def _v32_edits(spec: mujoco.MjSpec) -> None:
    """The 2011 Nao (V3.2): shorter arm links and the narrower shoulder roll."""
    for side, sign in (("L", 1.0), ("R", -1.0)):
        spec.body(side + "Elbow").pos = [0.090, 0.0, 0.0]  # UpperArmLength 90 mm
        spec.body(("l" if side == "L" else "r") + "_wrist").pos = [0.05055, 0.0, 0.0]
        roll = spec.joint(side + "ShoulderRoll")
        roll.range = [0.0, np.pi / 2] if sign > 0 else [-np.pi / 2, 0.0]
        geom = spec.geom(side + "Bicep_geom")
        geom.fromto = [0.0, 0.0, 0.0, 0.08, 0.0, 0.0]


CHAINS = {"head": "Neck", "left": "LShoulder", "right": "RShoulder"}


def _drop_chains(spec: mujoco.MjSpec, keep) -> None:
    """Delete the kinematic chains not in ``keep`` (bodies, their joints, actuators)."""
    for chain, root in CHAINS.items():
        if chain in keep:
            continue
        body = spec.body(root)
        joints, stack = set(), [body]
        while stack:
            b = stack.pop()
            joints.update(j.name for j in b.joints)
            stack.extend(b.bodies)
        for act in list(spec.actuators):
            if act.target in joints:
                spec.delete(act)
        spec.delete(body)


def _put_model(model: mujoco.MjModel) -> mjx.Model:
    """``mjx.put_model``, with MJX's static copy of the geoms' bounding radii (read
    only by height-field collisions) zeroed when the model has no height field: the
    Nao versions differ in their geoms' sizes, and a static field that differs makes
    every program taking the model as an argument compile once per version."""
    m = mjx.put_model(model)
    impl = getattr(m, "_impl", None)
    hfield = int(mujoco.mjtGeom.mjGEOM_HFIELD)
    if hasattr(impl, "geom_rbound_hfield") and not np.any(model.geom_type == hfield):
        zeros = np.zeros_like(impl.geom_rbound_hfield)
        m = m.replace(_impl=impl.replace(geom_rbound_hfield=zeros))
    return m


def load_nao(version: str = "v5", *, chains=("head", "left", "right")) -> Nao:
    """Load the simulated Nao (upper body, torso fixed at standing height).

    Args:
      version: ``"v5"`` (default), ``"v4"``/``"v6"`` (same arm kinematics as V5) or
        ``"v3.2"`` (the thesis' robot).
      chains: which of ``"head"``, ``"left"``, ``"right"`` to keep; a task that only
        moves one arm simulates faster without the others (MJX cost grows with the
        number of joints).

    Returns:
      :class:`Nao`.
    """
    if version not in VERSIONS:
        raise ValueError(f"version must be one of {VERSIONS}, got {version!r}")
    path = resources.files("hrijax.sim") / "assets" / "nao_v5.xml"
    chains = tuple(chains)
    unknown = [c for c in chains if c not in CHAINS]
    if unknown or not chains:
        raise ValueError(f"chains must be a non-empty subset of {tuple(CHAINS)}, got {chains!r}")
    spec = mujoco.MjSpec.from_file(str(path))
    if version == "v3.2":
        _v32_edits(spec)
    _drop_chains(spec, chains)
    # one name for every version: the model's name table is then the same, and with it
    # the MJX model's static fields (a program taking the model as an argument compiles
    # once for V5 and V3.2, e.g. :func:`hrijax.tasks.gestures.play`)
    spec.modelname = "nao"
    model = spec.compile()
    names = tuple(model.joint(i).name for i in range(model.njnt))
    vel = np.array([VELOCITY_LIMITS[n[1:] if n[0] in "LR" else n] for n in names])
    home = np.array(
        [
            HOME.get(n[1:], (0.0, 0.0))[0 if n[0] == "L" else 1] if n[0] in "LR" else 0.0
            for n in names
        ]
    )
    home = np.clip(home, model.jnt_range[:, 0], model.jnt_range[:, 1])
    return Nao(
        version=version,
        mj=model,
        mjx=_put_model(model),
        joint_names=names,
        lower=model.jnt_range[:, 0].copy(),
        upper=model.jnt_range[:, 1].copy(),
        velocity_limit=vel,
        home=home,
    )
