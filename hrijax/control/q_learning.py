"""Tabular Q-learning for the table lift's reactive controller (thesis 4.4.1, Algorithm 1).

The environment is the table's incline ``d = z_robot - z_human`` (mm) quantized into
``n_states`` states (Fig. 4.3); an action moves the robot's hand by
``actions[a] * step`` mm; the reward is the decrease of the incline's magnitude,
``r = |d| - |d'|`` (eq. 4.11). During learning the human holds still, so
``d' = clip(d + actions[a] * step)``.

Guided Q-learning (Algorithm 1) takes, in the current state, the least-visited
action (ties broken at random by the key) and updates
``Q(s, a) += alpha (r + gamma max_a' Q(s', a') - Q(s, a))``. "Converged" is defined
here as: the greedy policy equals the optimal policy of the quantized task and never
changes again until ``n_steps``; the iteration is the first step from which that
holds (``-1`` if it never does).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from hrijax._checks import check_finite, check_int, check_positive, is_concrete, real_float

__all__ = [
    "LearningResult",
    "TableLiftEnv",
    "convergence_iteration",
    "epsilon_greedy_q_learning",
    "guided_q_learning",
    "mix_actions",
]


@dataclasses.dataclass(frozen=True)
class TableLiftEnv:
    """The quantized table-lift task (static configuration).

    Attributes:
      edges: increasing incline thresholds (mm) between the ``len(edges) + 1`` states;
        the default gives 5 states: < -30, -30..-10, -10..10, 10..30, > 30 mm.
      actions: hand moves in units of ``step`` (thesis: +2, +1, 0, -1, -2).
      step: the smallest precise Nao arm move, mm (thesis: 2 cm).
      limit: the incline is clipped to +-limit mm while learning (arm range).
    """

    edges: tuple[float, ...] = (-30.0, -10.0, 10.0, 30.0)
    actions: tuple[int, ...] = (2, 1, 0, -1, -2)
    step: float = 20.0
    limit: float = 80.0

    def __post_init__(self):
        e = np.asarray(self.edges, float)
        if e.ndim != 1 or e.size < 1 or np.any(np.diff(e) <= 0):
            raise ValueError(f"edges must be a non-empty increasing sequence, got {self.edges}")
        if len(self.actions) < 2:
            raise ValueError(f"actions must hold at least 2 moves, got {self.actions}")
        check_positive(self.step, "step")
        check_positive(self.limit, "limit")

    @property
    def n_states(self) -> int:
        return len(self.edges) + 1

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    def moves(self, dtype=None) -> jax.Array:
        """``(n_actions,)`` hand displacements, mm."""
        return jnp.asarray(self.actions, dtype or jnp.result_type(float)) * self.step

    def state(self, incline):
        """State index of an incline (mm), Fig. 4.3."""
        return jnp.searchsorted(jnp.asarray(self.edges, jnp.result_type(float)), incline)

    def transition(self, incline, action):
        """``(next_incline, reward)`` with the human still: eq. 4.11."""
        nxt = jnp.clip(incline + self.moves()[action], -self.limit, self.limit)
        return nxt, jnp.abs(incline) - jnp.abs(nxt)

    def optimal_policy(self, n_grid: int = 401) -> np.ndarray:
        """Per state, the action with the largest mean one-step reward over the state's
        inclines (a fine grid within +-limit): with gamma small, Q's greedy target."""
        d = np.linspace(-self.limit, self.limit, n_grid)
        s = np.searchsorted(np.asarray(self.edges), d)
        nxt = np.clip(
            d[:, None] + np.asarray(self.actions)[None] * self.step, -self.limit, self.limit
        )
        r = np.abs(d)[:, None] - np.abs(nxt)
        return np.array([np.argmax(r[s == k].mean(0)) for k in range(self.n_states)])


class LearningResult(NamedTuple):
    """``q (S, A)``, ``visits (S, A)``, ``greedy (n_steps, S)`` policy after every step,
    ``states (n_steps,)`` visited, ``actions (n_steps,)`` taken."""

    q: jax.Array
    visits: jax.Array
    greedy: jax.Array
    states: jax.Array
    actions: jax.Array


def _learn(key, env: TableLiftEnv, n_steps, alpha, gamma, choose):
    check_positive(alpha, "alpha")
    check_positive(gamma, "gamma", allow_zero=True)
    n_steps = check_int(n_steps, "n_steps", minimum=1)
    S, A = env.n_states, env.n_actions
    k0, key = jax.random.split(key)
    d0 = jax.random.uniform(k0, (), minval=-env.limit, maxval=env.limit)

    def body(carry, k):
        q, visits, d = carry
        s = env.state(d)
        a = choose(k, q[s], visits[s])
        d2, r = env.transition(d, a)
        s2 = env.state(d2)
        q = q.at[s, a].add(alpha * (r + gamma * jnp.max(q[s2]) - q[s, a]))
        visits = visits.at[s, a].add(1)
        return (q, visits, d2), (jnp.argmax(q, axis=1), s, a)

    init = (jnp.zeros((S, A)), jnp.zeros((S, A), jnp.int32), d0)
    (q, visits, _), (greedy, states, actions) = lax.scan(body, init, jax.random.split(key, n_steps))
    return LearningResult(q, visits, greedy, states, actions)


def _random_choice(key, mask):
    """A uniformly random index among the True entries of ``mask``."""
    return jax.random.categorical(key, jnp.where(mask, 0.0, -jnp.inf))


def guided_q_learning(key, env: TableLiftEnv, n_steps: int, alpha=0.9, gamma=0.2) -> LearningResult:
    """Algorithm 1: in state ``s`` take the least-visited action (random tie-break).

    Args:
      key: ``jax.random`` key (start incline and tie-breaks). env: :class:`TableLiftEnv`.
      n_steps: learning iterations (static). alpha, gamma: thesis 0.9 and 0.2.
    """

    def least_visited(k, q_s, visits_s):
        return _random_choice(k, visits_s == jnp.min(visits_s))

    return _learn(key, env, n_steps, alpha, gamma, least_visited)


def epsilon_greedy_q_learning(
    key, env: TableLiftEnv, n_steps: int, alpha=0.9, gamma=0.2, epsilon=0.2
) -> LearningResult:
    """The baseline: greedy on Q with probability ``1 - epsilon``, else a random action."""
    check_positive(epsilon, "epsilon", allow_zero=True)

    def eps_greedy(k, q_s, visits_s):
        k1, k2, k3 = jax.random.split(k, 3)
        greedy = _random_choice(k1, q_s == jnp.max(q_s))
        rand = jax.random.randint(k2, (), 0, q_s.shape[0])
        return jnp.where(jax.random.uniform(k3) < epsilon, rand, greedy)

    return _learn(key, env, n_steps, alpha, gamma, eps_greedy)


@jax.jit  # one program, not a dozen eager ops per shape
def convergence_iteration(greedy, optimal):
    """First iteration (1-based) from which ``greedy (..., n_steps, S)`` equals
    ``optimal (S,)`` at every later step; ``-1`` where it never settles."""
    greedy = jnp.asarray(greedy)
    opt = jnp.reshape(jnp.asarray(optimal), (1,) * (greedy.ndim - 1) + (-1,))
    ok = jnp.all(greedy == opt, axis=-1)  # (..., n_steps)
    # suffix-all: ok from step t to the end
    settled = jnp.flip(jnp.cumprod(jnp.flip(ok, -1), -1), -1).astype(bool)
    n = greedy.shape[-2]
    first = jnp.argmax(settled, axis=-1)
    return jnp.where(settled[..., -1], first + 1, -1) if n else first


def mix_actions(confidence, proactive, reactive):
    """Eq. 4.10: ``a = C * a_proactive + (1 - C) * a_reactive`` (C in [0, 1])."""
    c = real_float(confidence, "confidence")
    if is_concrete(c) and not np.all((np.asarray(c) >= 0) & (np.asarray(c) <= 1)):
        raise ValueError(f"confidence must lie in [0, 1], got {confidence!r}")
    proactive, reactive = real_float(proactive, "proactive"), real_float(reactive, "reactive")
    check_finite(proactive, "proactive")
    check_finite(reactive, "reactive")
    return c * proactive + (1.0 - c) * reactive
