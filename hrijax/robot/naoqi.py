"""A real Nao as a robot backend, over NAOqi's ``ALMotion`` (the ``qi`` package).

``NaoqiBackend.connect("tcp://nao.local:9559")`` opens a ``qi.Session`` (install the
``robot`` extra: ``pip install 'hrijax[robot]'``, libqi-python for Python 3.12);
``NaoqiBackend(session)`` takes any object with ``service("ALMotion")``, e.g. a fake
in tests. Commands go out as ``ALMotion.setAngles(names, angles, fractionMaxSpeed)``
(non-blocking; NAOqi interpolates), reads as ``ALMotion.getAngles(names, True)`` (the
joint sensors); NAOqi's units are radians and its names are ours.
"""

from __future__ import annotations

import time

import numpy as np

from hrijax.robot.mjx import RIGHT_ARM

__all__ = ["NaoqiBackend"]


class NaoqiBackend:
    """A Nao driven through ``ALMotion``, one command per ``period`` seconds.

    Args:
      session: a connected ``qi.Session`` (or anything with ``service(name)``).
      joint_names: the driven joints (default the right arm), NAOqi names.
      period: seconds per command; :meth:`command` returns at the next period's start.
      stiffness: if not None, ``setStiffnesses(joint_names, stiffness)`` at start (the
        joints do not move without stiffness).
      clock, sleep: time source and sleep (``time.monotonic``, ``time.sleep``).
    """

    def __init__(
        self,
        session,
        *,
        joint_names=RIGHT_ARM,
        period: float = 0.1,
        stiffness: float | None = 1.0,
        clock=time.monotonic,
        sleep=time.sleep,
    ):
        if not hasattr(session, "service"):
            raise TypeError("session must be a qi.Session (an object with .service(name))")
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.joint_names = tuple(joint_names)
        self.period = float(period)
        self.motion = session.service("ALMotion")
        self._clock, self._sleep = clock, sleep
        if stiffness is not None:
            self.motion.setStiffnesses(list(self.joint_names), float(stiffness))
        self._t0 = clock()
        self._next = self._t0 + self.period
        self._last = None

    @classmethod
    def connect(cls, url: str = "tcp://nao.local:9559", **kwargs) -> NaoqiBackend:
        """Open a ``qi.Session`` to ``url`` and return the backend on it."""
        try:
            import qi
        except ImportError as err:
            raise ImportError(
                "a real Nao needs the qi package: pip install 'hrijax[robot]'"
            ) from err
        session = qi.Session()
        try:
            session.connect(url)
        except RuntimeError as err:
            raise ConnectionError(f"cannot reach NAOqi at {url}: {err}") from err
        return cls(session, **kwargs)

    def read(self):
        """``(t, q, dq)``: seconds since start, sensed angles (rad), and the velocity by
        finite difference from the previous read (rad/s; zeros at the first)."""
        t = self._clock() - self._t0
        q = np.asarray(self.motion.getAngles(list(self.joint_names), True), np.float64)
        if q.shape != (len(self.joint_names),):
            raise RuntimeError(
                f"ALMotion.getAngles returned {q.shape} angles, expected {len(self.joint_names)}"
            )
        if self._last is None or t <= self._last[0]:
            dq = np.zeros_like(q)
        else:
            dq = (q - self._last[1]) / (t - self._last[0])
        self._last = (t, q)
        return t, q, dq

    def command(self, q_target, max_speed_fraction: float = 1.0) -> None:
        q = np.asarray(q_target, np.float64)
        if q.shape != (len(self.joint_names),):
            raise ValueError(f"q_target must have shape ({len(self.joint_names)},), got {q.shape}")
        self.motion.setAngles(
            list(self.joint_names), [float(v) for v in q], float(max_speed_fraction)
        )
        wait = self._next - self._clock()
        if wait > 0:
            self._sleep(wait)
        self._next = max(self._next + self.period, self._clock())

    def close(self) -> None:
        pass
