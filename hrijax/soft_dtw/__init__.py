"""DTW, soft-DTW, generalization of demonstrations and missing data (thesis ch. 2).

Core functions take ONE pair / one set of demos; batch with ``jax.vmap``.
``pairwise_dtw`` is the one batched helper (all pairs). The jitted functions compile
with :func:`kernel_compiler_options` (512-bit vectors on an AVX-512 CPU); pass them to
your own ``jax.jit`` around these functions to get the same kernels.
"""

from hrijax._xla import wide_vector_options as kernel_compiler_options
from hrijax.series import (  # re-exported: the series tools' home is hrijax.series
    missing_mask,
    moving_average,
    pchip_fill,
    remove_segments,
    time_normalize,
)
from hrijax.soft_dtw.barycenter import BarycenterResult, dba, soft_dtw_barycenter
from hrijax.soft_dtw.dtw import DTWResult, dtw, dtw_distance, frechet_distance, pairwise_dtw
from hrijax.soft_dtw.missing import (
    MissingResults,
    generalize_interpolated,
    generalize_mdtw,
    generalize_missing,
)
from hrijax.soft_dtw.pipeline import (
    GeneralizeResult,
    generalize,
    select_template,
    warp_to,
    weighted_average,
)
from hrijax.soft_dtw.soft import soft_dtw, soft_dtw_divergence, soft_dtw_from_cost

__all__ = [
    "BarycenterResult",
    "DTWResult",
    "GeneralizeResult",
    "MissingResults",
    "dba",
    "dtw",
    "dtw_distance",
    "frechet_distance",
    "generalize",
    "generalize_interpolated",
    "generalize_mdtw",
    "generalize_missing",
    "kernel_compiler_options",
    "missing_mask",
    "moving_average",
    "pairwise_dtw",
    "pchip_fill",
    "remove_segments",
    "select_template",
    "soft_dtw",
    "soft_dtw_barycenter",
    "soft_dtw_divergence",
    "soft_dtw_from_cost",
    "time_normalize",
    "warp_to",
    "weighted_average",
]
