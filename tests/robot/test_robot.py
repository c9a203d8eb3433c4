"""Robot backends: the MJX Nao, a NAOqi Nao (fake session), the safety layer."""

import jax
import numpy as np
import pytest

from hrijax import robot
from hrijax.robot import mjx as mjx_module
from hrijax.sim import load_nao, rollout


class FakeMotion:
    """ALMotion as NAOqi answers it: records the calls; an ideal robot (getAngles
    returns the last angles set)."""

    def __init__(self, angles: dict):
        self.angles = dict(angles)
        self.calls = []

    def setStiffnesses(self, names, stiffness):
        self.calls.append(("setStiffnesses", list(names), stiffness))

    def setAngles(self, names, angles, fraction):
        assert all(isinstance(a, float) for a in angles)
        self.calls.append(("setAngles", list(names), list(angles), fraction))
        self.angles.update(zip(names, angles, strict=True))

    def getAngles(self, names, use_sensors):
        self.calls.append(("getAngles", list(names), use_sensors))
        return [self.angles[n] for n in names]


class FakeSession:
    def __init__(self, motion):
        self.motion = motion

    def service(self, name):
        assert name == "ALMotion"
        return self.motion


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        assert seconds >= 0
        self.now += seconds


@pytest.fixture(scope="module")
def nao():
    return load_nao()


@pytest.fixture(scope="module")
def mjx_backend(nao):
    return robot.MjxBackend(nao)


def _naoqi(nao):
    home = {name: float(nao.home[nao.joint_index(name)]) for name in robot.RIGHT_ARM}
    motion, clock = FakeMotion(home), FakeClock()
    backend = robot.NaoqiBackend(FakeSession(motion), clock=clock, sleep=clock.sleep)
    return backend, motion, clock


def _targets(nao, T=12):
    """A right-arm path from home that leaves the ranges and moves too fast."""
    home = nao.home[nao.arm_indices("R")]
    ramp = np.linspace(0.0, 1.0, T)[:, None]
    path = home + ramp * np.array([-2.5, -1.2, 0.8, 0.9, 3.0])
    path[-2:] = home  # snap back: faster than the joints may move
    return path


def test_mjx_backend_equals_a_rollout_of_the_same_commands(nao):
    backend = robot.MjxBackend(nao)
    targets = _targets(nao, 8)
    q = np.tile(nao.home, (8, 1))
    q[:, nao.arm_indices("R")] = targets
    ref = rollout(nao, q)
    got = []
    for row in targets:
        backend.command(row)
        got.append(backend.read()[1])
    np.testing.assert_allclose(
        np.stack(got), np.asarray(ref.qpos)[:, nao.arm_indices("R")], atol=1e-5
    )
    assert backend.read()[0] == pytest.approx(0.8)
    # a second backend of the same Nao reuses the first one's compiled period
    programs = mjx_module._advance._cache_size()
    again = robot.MjxBackend(nao)
    again.command(targets[0])
    np.testing.assert_array_equal(again.read()[1], got[0])
    assert mjx_module._advance._cache_size() == programs


def test_naoqi_backend_sends_what_the_mjx_backend_executes(nao, mjx_backend):
    targets = _targets(nao)
    on_mjx = robot.replay(robot.SafetyLayer(mjx_backend), targets, max_speed_fraction=0.5)
    backend, motion, clock = _naoqi(nao)
    on_nao = robot.replay(robot.SafetyLayer(backend), targets, max_speed_fraction=0.5)
    sent = [c for c in motion.calls if c[0] == "setAngles"]
    assert len(sent) == len(targets)
    assert all(c[1] == list(robot.RIGHT_ARM) and c[3] == 0.5 for c in sent)
    np.testing.assert_array_equal(np.array([c[2] for c in sent]), on_mjx.commanded)
    np.testing.assert_array_equal(on_nao.commanded, on_mjx.commanded)
    assert motion.calls[0] == ("setStiffnesses", list(robot.RIGHT_ARM), 1.0)
    assert all(c[2] is True for c in motion.calls if c[0] == "getAngles")  # sensed angles
    # one command per period of wall time
    np.testing.assert_allclose(np.diff(on_nao.times), 0.1, atol=1e-9)
    assert (on_mjx.range_clamps, on_mjx.speed_clamps) == (on_nao.range_clamps, on_nao.speed_clamps)
    assert on_mjx.range_clamps > 0 and on_mjx.speed_clamps > 0


def test_safety_layer_clamps_ranges_and_speeds_before_the_backend(nao):
    backend, motion, _ = _naoqi(nao)
    arm = robot.SafetyLayer(backend)
    lim = arm.limits
    far = np.where(np.arange(5) % 2, lim.upper + 1.0, lim.lower - 1.0)
    for _ in range(40):
        arm.command(far, 1.0)
    sent = np.array([c[2] for c in motion.calls if c[0] == "setAngles"])
    assert (sent >= lim.lower - 1e-12).all() and (sent <= lim.upper + 1e-12).all()
    steps = np.abs(np.diff(np.vstack([nao.home[nao.arm_indices("R")], sent]), axis=0))
    assert (steps <= lim.velocity * 0.1 + 1e-12).all()
    np.testing.assert_allclose(sent[-1], np.clip(far, lim.lower, lim.upper))  # got there
    assert arm.range_clamps == 200 and arm.speed_clamps > 0
    slow = robot.SafetyLayer(_naoqi(nao)[0], max_speed_fraction=0.1)
    q0 = slow.read()[1]
    step = slow.safe(q0 + 10.0, 1.0) - q0  # the layer's cap wins over the call's
    np.testing.assert_allclose(
        np.abs(step),
        np.minimum(0.1 * lim.velocity * 0.1, np.abs(np.clip(q0 + 10, lim.lower, lim.upper) - q0)),
    )


def test_bad_commands_raise_before_anything_is_sent(nao):
    backend, motion, _ = _naoqi(nao)
    arm = robot.SafetyLayer(backend)
    n_calls = len(motion.calls)
    with pytest.raises(ValueError, match="NaN or inf"):
        arm.command(np.full(5, np.nan))
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        arm.command(np.zeros(4))
    with pytest.raises(ValueError, match=r"max_speed_fraction must be in \(0, 1\]"):
        arm.command(np.zeros(5), 1.5)
    assert len(motion.calls) == n_calls
    with pytest.raises(TypeError, match="SafetyLayer"):
        robot.replay(backend, np.zeros((3, 5)))
    with pytest.raises(TypeError, match="implement hrijax.robot.Backend"):
        robot.SafetyLayer(object())
    with pytest.raises(ValueError, match="NAOqi URL"):
        robot.open_robot("nao.local")
    with pytest.raises(TypeError, match="qi.Session"):
        robot.NaoqiBackend(object())


def test_batched_mjx_backend(nao):
    backend = robot.MjxBackend(nao, batch=2)
    arm = robot.SafetyLayer(backend)
    targets = _targets(nao, 5)
    both = np.stack([targets, np.tile(targets[:1], (5, 1))], axis=1)  # robot 2 stays home
    played = robot.replay(arm, both)
    assert played.executed.shape == (5, 2, 5)
    np.testing.assert_allclose(played.executed[:, 1], np.tile(targets[:1], (5, 1)), atol=2e-3)
    assert np.abs(played.executed[-1, 0] - played.executed[-1, 1]).max() > 0.1


def test_the_table_lift_controller_runs_unchanged_on_both_backends(nao):
    from hrijax import control as C
    from hrijax.tasks import lift_loop as L

    arm = L.lift_arm(nao)
    q = C.guided_q_learning(jax.random.PRNGKey(0), C.TableLiftEnv(), 200).q
    controller = L.lift_controller(
        q, L.LiftParams(0.45, 1.0, 70.0), z_max=float(arm.height_grid[-1])
    )

    def human(t):  # lifts 150 mm in 2 s after 0.5 s, then holds
        return 150.0 * float(np.clip((t - 0.5) / 2.0, 0.0, 1.0))

    rest = {n: float(arm.q_rest[nao.joint_index(n)]) for n in robot.RIGHT_ARM}
    motion, clock = FakeMotion(rest), FakeClock()
    real = robot.NaoqiBackend(FakeSession(motion), clock=clock, sleep=clock.sleep)
    sim = robot.MjxBackend(nao, q0=arm.q_rest)
    for backend in (real, sim):
        lift = robot.drive_lift(robot.SafetyLayer(backend), controller, arm, human, 40)
        assert lift.z2.shape == (40,) and np.isfinite(lift.target).all()
        assert abs(lift.z2[-1] - 150.0) < 25.0, lift.z2  # the robot's end follows the human's
        assert lift.z2[5] < 20.0 < lift.z2[25]
    sent = np.array([c[2] for c in motion.calls if c[0] == "setAngles"])
    assert sent.shape == (40, 5) and (np.ptp(sent[:, 1:], axis=0) < 1e-12).all()  # pitch only
