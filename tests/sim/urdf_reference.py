"""SoftBank's Nao URDF (shipped by qibullet) as a numpy forward-kinematics reference."""

import importlib.util
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest


def urdf_path() -> Path:
    spec = importlib.util.find_spec("qibullet")
    if spec is None or spec.origin is None:
        pytest.skip("qibullet not installed (pip install --no-deps qibullet)")
    path = Path(spec.origin).parent / "robot_data" / "nao.urdf"
    if not path.exists():
        pytest.skip(f"{path} missing")
    return path


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _rpy(r, p, y):
    return _axis_angle([0, 0, 1], y) @ _axis_angle([0, 1, 0], p) @ _axis_angle([1, 0, 0], r)


class URDF:
    def __init__(self, path):
        root = ET.parse(path).getroot()
        self.joints = {}
        for j in root.findall("joint"):
            o = j.find("origin")
            xyz = np.fromstring(o.get("xyz", "0 0 0"), sep=" ") if o is not None else np.zeros(3)
            rpy = np.fromstring(o.get("rpy", "0 0 0"), sep=" ") if o is not None else np.zeros(3)
            a = j.find("axis")
            lim = j.find("limit")
            self.joints[j.get("name")] = dict(
                type=j.get("type"),
                parent=j.find("parent").get("link"),
                child=j.find("child").get("link"),
                xyz=xyz,
                R=_rpy(*rpy),
                axis=np.fromstring(a.get("xyz"), sep=" ") if a is not None else None,
                lower=float(lim.get("lower")) if lim is not None else None,
                upper=float(lim.get("upper")) if lim is not None else None,
                velocity=float(lim.get("velocity")) if lim is not None else None,
            )
        self.by_child = {v["child"]: k for k, v in self.joints.items()}

    def link_pose(self, link, q: dict):
        """World (torso-frame) pose of ``link`` for joint angles ``q`` (name -> rad)."""
        chain = []
        while link in self.by_child:
            name = self.by_child[link]
            chain.append(name)
            link = self.joints[name]["parent"]
        R, p = np.eye(3), np.zeros(3)
        for name in reversed(chain):
            j = self.joints[name]
            p = p + R @ j["xyz"]
            R = R @ j["R"]
            if j["type"] == "revolute":
                R = R @ _axis_angle(j["axis"], q.get(name, 0.0))
        return p, R
