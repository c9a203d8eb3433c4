"""The LASA handwriting benchmark, leave one demonstration out (beyond chapter 3).

Each LASA shape has 7 demonstrations of a 2-D motion (mm) that ends at the origin.
For fold ``i`` every method learns from the other 6 demonstrations and reproduces
demonstration ``i`` given its start and its goal (first and last samples); the
reproduction is compared with demonstration ``i`` by
:func:`hrijax.metrics.trajectory_errors` (RMSE, swept error area, DTW, Frechet).
Demonstrations are time-normalized to ``n_steps`` samples first.

The methods (:data:`METHODS`):

- ``"gmr"``: the thesis' method (chapter 3): a GMM on ``(t, x, y)`` by EM (time
  initialization), GMR on ``t``. Time-driven: it ignores the start and goal it is
  given, so it reproduces the training demonstrations' mean start.
- ``"tpgmm"``: a TP-GMM (:func:`hrijax.gmm.fit_tpgmm`) with two frames, the start
  and the goal (origins at the demonstration's first and last sample, the world's
  axes); reproduced by :func:`hrijax.gmm.tp_gmr` in the held-out frames.
- ``"dmp"``: ``movement_primitives.dmp.DMP`` imitating the mean of the 6 training
  demonstrations (the forcing term is linear in the demonstration, so this equals
  averaging the weights of 6 per-demonstration DMPs), run from the held-out start
  to its goal.
- ``"promp"``: ``movement_primitives.promp.ProMP`` fitted to the 6 demonstrations
  (its EM), conditioned on the held-out start (t = 0) and goal (t = 1), mean path.

For the GMMs, ``K`` is chosen per shape among ``min_components..max_components`` by
the held-out demonstrations' mean log-likelihood (one ``K`` per shape for all its
folds); DMP and ProMP use ``n_weights`` basis functions per dimension, fixed before
running. ``movement-primitives`` is the ``baselines`` extra (imported only here).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hrijax import gmm as G
from hrijax import metrics
from hrijax._checks import is_concrete
from hrijax._parallel import map_split
from hrijax.gmm.em import check_active

__all__ = [
    "METHODS",
    "Config",
    "Folds",
    "Reproduction",
    "Summary",
    "evaluate",
    "folds",
    "reproduce_dmp",
    "reproduce_gmm",
    "reproduce_promp",
    "select_components",
    "summarize",
]

METHODS = ("gmr", "tpgmm", "dmp", "promp")
# select_components' candidate K per compiled program (see there): the default
# 2..10 in one
K_GROUP = 9


@dataclasses.dataclass(frozen=True)
class Config:
    """The benchmark's protocol. Lengths in mm.

    n_steps: samples per demonstration. min_components, max_components: the GMMs' K
    candidates. reg: EM's covariance floor (mm^2). max_iter, tol: EM's stopping rule.
    n_weights: DMP and ProMP basis functions per dimension. condition_std: the
    ProMP's via-point standard deviation at the start and goal (mm).
    """

    n_steps: int = 100
    min_components: int = 2
    max_components: int = 10
    reg: float = 1e-3
    max_iter: int = 200
    tol: float = 1e-6
    n_weights: int = 25
    condition_std: float = 0.1

    def validate(self):
        if self.n_steps < 4:
            raise ValueError(f"config key 'n_steps' must be >= 4, got {self.n_steps}")
        if not 1 <= self.min_components <= self.max_components:
            raise ValueError(
                "config keys need 1 <= min_components <= max_components, got "
                f"{self.min_components} and {self.max_components}"
            )
        if self.reg <= 0 or self.condition_std <= 0 or self.n_weights < 2:
            raise ValueError("config keys reg > 0, condition_std > 0, n_weights >= 2 required")


class Folds(NamedTuple):
    """Leave-one-out folds of ``S`` shapes with ``N`` demos each: ``train (S, N, N-1,
    T, 2)`` (fold ``i`` without demo ``i``) and ``held (S, N, T, 2)`` (demo ``i``)."""

    train: jax.Array
    held: jax.Array


def folds(demos) -> Folds:
    """Folds of ``demos (S, N, T, 2)`` (mm); N >= 3."""
    if is_concrete(demos):  # on the host: the eager gather compiled 5 programs
        demos = np.asarray(demos)
        demos = demos.astype(jax.dtypes.canonicalize_dtype(demos.dtype), copy=False)
    else:
        demos = jnp.asarray(demos)
    if demos.ndim != 4 or demos.shape[-1] != 2 or demos.shape[1] < 3:
        raise ValueError(f"demos must have shape (S, N >= 3, T, 2), got {demos.shape}")
    N = demos.shape[1]
    index = np.array([[j for j in range(N) if j != i] for i in range(N)])
    return Folds(*jax.device_put((demos[:, index], demos)))


def _with_time(paths):
    """``(..., T, 2)`` -> ``(..., T, 3)`` with a normalized time column first."""
    T = paths.shape[-2]
    t = jnp.broadcast_to(
        jnp.linspace(0.0, 1.0, T, dtype=paths.dtype)[:, None], (*paths.shape[:-1], 1)
    )
    return jnp.concatenate([t, paths], axis=-1)


def _in_frames(paths):
    """``paths (M, T, 2)`` -> ``(2, M*T, 3)``: each demo in its start and goal frame."""
    x = _with_time(paths)
    origins = _with_time(paths[:, jnp.array([0, -1])]).at[..., 0].set(0.0)  # (M, 2, 3)
    local = x[None] - jnp.moveaxis(origins, 1, 0)[:, :, None]  # (2, M, T, 3)
    return local.reshape(2, -1, 3)


def _one_fold(key, train, held, K: int, method: str, config: Config, n_active=None):
    """Reproduce ``held (T, 2)`` from ``train (M, T, 2)``: ``(path (T, 2), held-out ll)``."""
    kw = dict(
        init="time", reg=config.reg, max_iter=config.max_iter, tol=config.tol, n_active=n_active
    )
    T = held.shape[0]
    t = jnp.linspace(0.0, 1.0, T, dtype=held.dtype)
    if method == "gmr":
        gm, _ = G.fit_gmm(key, _with_time(train).reshape(-1, 3), K, **kw)
        path = G.gmr(gm, t, [0], [1, 2]).mean
        return path, G.log_likelihood(gm, _with_time(held))
    tp, _ = G.fit_tpgmm(key, _in_frames(train), K, **kw)
    A, b = G.task_frames(
        jnp.broadcast_to(jnp.eye(2, dtype=held.dtype), (2, 2, 2)), held[jnp.array([0, -1])]
    )
    path = G.tp_gmr(tp, A, b, t, [0], [1, 2]).mean
    return path, G.tp_log_likelihood(tp, _in_frames(held[None]))


class Reproduction(NamedTuple):
    """``paths (S, N, T, 2)`` (mm) and the held-out mean log-likelihood ``(S, N)``."""

    paths: jax.Array
    log_likelihood: jax.Array


def reproduce_gmm(
    key, f: Folds, K: int, method: str = "gmr", config: Config = Config(), n_active=None
):
    """``"gmr"`` or ``"tpgmm"`` reproductions of every fold with ``K`` components:
    one compiled call over all shapes and folds, each fold's fit the one it gets
    alone (the folds split across the local devices). Returns :class:`Reproduction`.

    ``n_active``: optional int in ``1..K`` (traced, so one compile serves every
    value): only the first ``n_active`` of the ``K`` components are used (the fits of
    ``K = n_active`` up to float rounding, at the cost of ``K`` components)."""
    return _reproduce_core(key, f, K, method, config, check_active(n_active, K))


@partial(jax.jit, static_argnames=("K", "method", "config"))
def _reproduce_core(key, f: Folds, K: int, method: str, config: Config, n_active):
    """The folds one after the other, split across the local devices: each EM stops
    at its own convergence and gets the numbers of its fit alone (a vmap over all
    folds runs every fit until the slowest converges, and its batched reductions round
    differently). The 30 LASA shapes x 7 folds on this 2-core CPU, 2 host devices
    (``hrijax reproduce``'s default), K = 2..10: GMR 15.6 -> 7.1 s and TP-GMM 27.1 ->
    13.7 s after compiling; on one device the same time as the vmap (14.7 / 14.0 s)."""
    one = lambda tr, h: _one_fold(key, tr, h, K, method, config, n_active)  # noqa: E731
    S, N = f.held.shape[:2]
    flat = [x.reshape(S * N, *x.shape[2:]) for x in (f.train, f.held)]
    out = map_split(one, *flat, batch_size=1)
    return Reproduction(*jax.tree.map(lambda x: x.reshape(S, N, *x.shape[1:]), out))


def select_components(key, f: Folds, method: str = "gmr", config: Config = Config()):
    """K per shape by the held-out mean log-likelihood: ``(paths (S, N, T, 2), K (S,),
    log_likelihood (nK, S))`` for the candidates ``min_components..max_components``.

    The candidates run in groups of :data:`K_GROUP` consecutive K, each group through
    one program compiled at its largest K with the unused components switched off
    (:func:`reproduce_gmm`'s ``n_active``: the same fits up to float rounding). On
    the 30 LASA shapes at K = 2..10 (GMR, then TP-GMM): one program per K took 20.0
    and 35.0 s, groups of 3 16.3 and 32.3 s, groups of 5 21.5 and 33.3 s (7.8 s less
    compiling than groups of 3). One group of 9 (the default: one program a method)
    took 18.4 and 29.6 s against groups of 5's 19.3 and 31.4 s in one sitting, with
    2.2 + 3.0 s of compiling against 5.7 + 11.3 (a group's compile no longer runs
    beside the previous group's fits): every shape kept its K, the summary moved in
    its 4th-5th digit (GMR's mean RMSE 5.4152 -> 5.4155 mm)."""
    if method not in ("gmr", "tpgmm"):
        raise ValueError(f"method must be 'gmr' or 'tpgmm', got {method!r}")
    config.validate()
    Ks = np.arange(config.min_components, config.max_components + 1)
    runs = []
    for g in range(0, len(Ks), K_GROUP):
        group = Ks[g : g + K_GROUP]
        compiled_K = int(group[-1])
        runs += [reproduce_gmm(key, f, compiled_K, method, config, jnp.int32(K)) for K in group]
    ll = np.stack([np.asarray(r.log_likelihood).mean(-1) for r in runs])  # (nK, S)
    best = np.argmax(ll, axis=0)
    paths = np.stack([np.asarray(runs[b].paths[s]) for s, b in enumerate(best)])
    return jnp.asarray(paths), Ks[best], ll


def _numpy_folds(f: Folds):
    return np.asarray(f.train, np.float64), np.asarray(f.held, np.float64)


def reproduce_dmp(f: Folds, config: Config = Config()):
    """DMP reproductions ``(S, N, T, 2)`` (see the module), a loop over folds."""
    from movement_primitives.dmp import DMP

    train, held = _numpy_folds(f)
    T = held.shape[2]
    t = np.linspace(0.0, 1.0, T)
    out = np.empty_like(held)
    for s, i in np.ndindex(held.shape[:2]):
        dmp = DMP(2, execution_time=1.0, dt=1.0 / (T - 1), n_weights_per_dim=config.n_weights)
        dmp.imitate(t, train[s, i].mean(0))
        dmp.configure(start_y=held[s, i, 0], goal_y=held[s, i, -1])
        out[s, i] = dmp.open_loop()[1][:T]
    return jnp.asarray(out, f.held.dtype)


def reproduce_promp(f: Folds, config: Config = Config()):
    """ProMP reproductions ``(S, N, T, 2)`` (see the module), a loop over folds."""
    from movement_primitives.promp import ProMP

    train, held = _numpy_folds(f)
    M, T = train.shape[2], held.shape[2]
    t = np.linspace(0.0, 1.0, T)
    cov = config.condition_std**2 * np.eye(2)
    out = np.empty_like(held)
    for s, i in np.ndindex(held.shape[:2]):
        promp = ProMP(2, n_weights_per_dim=config.n_weights)
        promp.imitate(np.tile(t, (M, 1)), train[s, i])
        promp = promp.condition_position(held[s, i, 0], cov, t=0.0)
        promp = promp.condition_position(held[s, i, -1], cov, t=1.0)
        out[s, i] = promp.mean_trajectory(t)
    return jnp.asarray(out, f.held.dtype)


@jax.jit
def evaluate(paths, f: Folds) -> metrics.TrajectoryErrors:
    """The four measures of ``paths (S, N, T, 2)`` against the held-out demos, each
    ``(S, N)`` (mm; swept error area mm^2)."""
    return jax.vmap(jax.vmap(metrics.trajectory_errors))(paths.astype(f.held.dtype), f.held)


class Summary(NamedTuple):
    """Per shape ``per_shape`` (each measure ``(S,)``, the mean over folds) and, over
    shapes, its ``mean`` and ``median`` (each measure a scalar)."""

    per_shape: metrics.TrajectoryErrors
    mean: metrics.TrajectoryErrors
    median: metrics.TrajectoryErrors


def summarize(errors: metrics.TrajectoryErrors) -> Summary:
    """Fold means per shape, then the mean and median over shapes."""
    per_shape = jax.tree.map(lambda e: jnp.mean(e, axis=-1), errors)
    return Summary(
        per_shape,
        jax.tree.map(jnp.mean, per_shape),
        jax.tree.map(jnp.median, per_shape),
    )
