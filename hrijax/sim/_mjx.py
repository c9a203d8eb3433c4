"""``mujoco.mjx``, imported without its optional-backend chatter.

MJX tries its Warp backend on import and prints "Failed to import warp: ..." when
the (GPU-only, optional) ``warp`` package is absent. hrijax uses the JAX backend, so
those lines are dropped; anything else MJX prints is passed on.
"""

from __future__ import annotations

import contextlib
import io
import sys

_out = io.StringIO()
with contextlib.redirect_stdout(_out):
    from mujoco import mjx  # noqa: E402
for _line in _out.getvalue().splitlines():
    if not _line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
        print(_line, file=sys.stdout)

__all__ = ["mjx", "mjx_jit", "mjx_promotion"]


@contextlib.contextmanager
def mjx_promotion():
    """MJX broadcasts and promotes dtypes implicitly: run it under the standard rules
    even where a user (or a test suite) set strict rank or dtype promotion."""
    import jax

    with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
        yield


def mjx_jit(fun=None, **jit_kwargs):
    """``jax.jit`` with XLA:CPU's ``CPU_OPT_PRESET_FAST_COMPILE`` preset on a CPU backend
    (the user's ``XLA_FLAGS`` preset wins; other backends: a plain ``jax.jit``), for
    programs that step MJX in long closed loops: the table lift's loop (50 trials x
    120 periods x 20 physics steps of the Nao arm) ran 816 -> 618 ms with it, the
    numbers the same up to float rounding. Measure yours both ways: the reaching
    task's programs (inverse kinematics, then a rollout) ran slower with it
    (:mod:`hrijax._xla`). Options apply where it is called at the top level; nested
    in another ``jit`` it is a plain ``jax.jit``. Usable as ``@mjx_jit`` or
    ``@mjx_jit(static_argnames=...)``."""
    from hrijax._xla import fast_compile_jit

    return fast_compile_jit(fun, **jit_kwargs)
