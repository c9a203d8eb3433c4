"""``mujoco.mjx``, imported without its optional-backend chatter.

MJX tries its Warp backend on import and prints "Failed to import warp: ..." when
the (GPU-only, optional) ``warp`` package is absent. hrijax uses the JAX backend, so
those lines are dropped; anything else MJX prints is passed on.
"""

from __future__ import annotations

import contextlib
import io
import sys

from hrijax._xla import fast_compile_jit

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


# the public name of hrijax._xla.fast_compile_jit (its docstring has what it does,
# what it was measured to give, and where it did not pay)
mjx_jit = fast_compile_jit
